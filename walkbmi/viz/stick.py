"""A matplotlib 3D stick figure of the biped with its foot triangles."""
from __future__ import annotations

import numpy as np

from walkbmi.coordinates import LEGS
from walkbmi.model import kinematics


def skeleton(params, q) -> dict:
    """World positions of the joints and foot points of configuration ``q``.

    Returns
    -------
    dict
        ``hips`` (torso frame origin), ``torso_com``, and per leg ``{leg}_hip``, ``{leg}_knee``,
        ``{leg}_ankle``, ``{leg}_h``, ``{leg}_rt``, ``{leg}_lt``.
    """
    p = params.values if hasattr(params, "values") else params
    poses = kinematics.forward_kinematics(p, q)
    o, R = poses["torso"]
    out = {"hips": o, "torso_com": o + R @ np.array([0, 0, p["c_torso"]])}
    for leg in LEGS:
        out[f"{leg}_hip"] = poses[f"{leg}_hip"][0]
        out[f"{leg}_knee"] = poses[f"{leg}_shank"][0]
        out[f"{leg}_ankle"] = poses[f"{leg}_foot"][0]
    for pt in kinematics.points(p):
        of, Rf = poses[pt.body]
        out[pt.name] = of + Rf @ np.asarray(pt.position, dtype=float)
    return out


def draw(params, q, ax=None, colors=("tab:red", "tab:blue"), limits=True):
    """Draw configuration ``q`` on a 3D axis (created when None) and return the axis.

    The stance leg is drawn in ``colors[0]``, the swing leg in ``colors[1]``; the torso as a line
    from the hips to its centre of mass.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        ax = plt.figure(figsize=(5, 6)).add_subplot(projection="3d")
    s = skeleton(params, q)
    ax.plot(*np.c_[s["hips"], s["torso_com"]], color="k", lw=4)
    ax.scatter(*s["torso_com"], color="k", s=30)
    for leg, c in zip(LEGS, colors):
        ax.plot(*np.c_[s["hips"], s[f"{leg}_hip"]], color="k", lw=3)
        ax.plot(*np.c_[s[f"{leg}_hip"], s[f"{leg}_knee"], s[f"{leg}_ankle"]], color=c, lw=3,
                marker="o", ms=4, label=f"{leg} leg")
        ax.plot(*np.c_[s[f"{leg}_h"], s[f"{leg}_rt"], s[f"{leg}_lt"], s[f"{leg}_h"]], color=c,
                lw=2)
        for k in ("h", "rt", "lt"):
            ax.plot(*np.c_[s[f"{leg}_ankle"], s[f"{leg}_{k}"]], color=c, lw=0.8, ls=":")
    ax.set_xlabel("x (lateral) [m]")
    ax.set_ylabel("y (forward) [m]")
    ax.set_zlabel("z [m]")
    if limits:
        c = s["hips"]
        r = 0.6
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(0, 2 * r)
        ax.set_box_aspect((1, 1, 1))
    return ax


def standing_configuration(params) -> np.ndarray:
    """Upright configuration with both feet flat on the ground (z = 0 at the soles)."""
    from walkbmi.coordinates import IDX, N_Q

    p = params.values if hasattr(params, "values") else params
    q = np.zeros(N_Q)
    q[IDX["z"]] = p["l_thigh"] + p["l_shank"] + p["ankle_height"]
    return q
