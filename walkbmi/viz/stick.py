"""A matplotlib 3D stick figure of the biped with its foot triangles."""
from __future__ import annotations

import numpy as np

from walkbmi.coordinates import LEGS
from walkbmi.model import kinematics
from walkbmi.viz.style import LEG_COLORS


def skeleton(params, q) -> dict:
    """World positions of the joints and foot points of configuration ``q``.

    Parameters
    ----------
    params : walkbmi.model.BipedParameters or dict
        The model's parameters (``model.params``).
    q : array_like (14,)
        Configuration.

    Returns
    -------
    dict
        ``hips`` (torso frame origin), ``torso_com``, and per leg ``{leg}_hip``, ``{leg}_knee``,
        ``{leg}_ankle``, ``{leg}_h``, ``{leg}_rt``, ``{leg}_lt``.

    Examples
    --------
    Standing, the heels are on the ground and the knees straight below the hips:

    >>> from walkbmi.viz.stick import skeleton, standing_configuration
    >>> s = skeleton(model.params, standing_configuration(model.params))
    >>> round(float(s["st_h"][2]), 9), bool(np.allclose(s["st_knee"][:2], s["st_hip"][:2]))
    (0.0, True)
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


def draw(params, q, ax=None, colors=(LEG_COLORS["st"], LEG_COLORS["sw"]), limits=True):
    """Draw configuration ``q`` as a 3D stick figure.

    The stance leg is drawn in ``colors[0]``, the swing leg in ``colors[1]``; the torso as a line
    from the hips to its centre of mass.

    Parameters
    ----------
    params : walkbmi.model.BipedParameters or dict
        The model's parameters (``model.params``).
    q : numpy.ndarray
        Configuration (n_q,).
    ax : mpl_toolkits.mplot3d.axes3d.Axes3D, optional
        Axis to draw on; a new figure's 3D axis when None.
    colors : tuple of str, optional
        Stance and swing leg colours (default :data:`walkbmi.viz.style.LEG_COLORS`).
    limits : bool, optional
        Centre a 1.2 m cube on the hips.

    Returns
    -------
    mpl_toolkits.mplot3d.axes3d.Axes3D
        The axis drawn on.

    Examples
    --------
    >>> import matplotlib.figure
    >>> from walkbmi.viz.stick import draw, standing_configuration
    >>> params = model.params
    >>> ax = matplotlib.figure.Figure().add_subplot(projection="3d")
    >>> ax = draw(params, standing_configuration(params), ax)
    >>> len(ax.lines) > 0
    True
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


def draw_side(params, q, ax, dy=0.0, colors=(LEG_COLORS["st"], LEG_COLORS["sw"])):
    """Draw configuration ``q`` as a stick figure seen from the side (y forward, z up).

    Parameters
    ----------
    params : walkbmi.model.BipedParameters or dict
        The model's parameters (``model.params``).
    q : numpy.ndarray
        Configuration (n_q,).
    ax : matplotlib.axes.Axes
        A 2D axis to draw on.
    dy : float, optional
        Forward offset (m) added to every point, to lay several configurations side by side.
    colors : tuple of str, optional
        Stance and swing leg colours.

    Returns
    -------
    dict
        The :func:`skeleton` of ``q`` (world points, without the offset).

    Examples
    --------
    >>> import matplotlib.figure
    >>> from walkbmi.viz.stick import draw_side, standing_configuration
    >>> params = model.params
    >>> ax = matplotlib.figure.Figure().add_subplot()
    >>> s = draw_side(params, standing_configuration(params), ax, dy=0.3)
    >>> len(ax.lines)
    5
    """
    s = skeleton(params, q)

    def yz(points):
        return [p[1] + dy for p in points], [p[2] for p in points]

    ax.plot(*yz([s["hips"], s["torso_com"]]), color="k", lw=3)
    for leg, c in (("sw", colors[1]), ("st", colors[0])):  # the stance leg in front
        ax.plot(*yz([s[f"{leg}_hip"], s[f"{leg}_knee"], s[f"{leg}_ankle"]]), color=c, lw=2,
                marker="o", ms=2.5)
        ax.plot(*yz([s[f"{leg}_ankle"], s[f"{leg}_h"], s[f"{leg}_rt"], s[f"{leg}_ankle"]]),
                color=c, lw=1.2)
    return s


def standing_configuration(params) -> np.ndarray:
    """Upright configuration with both feet flat on the ground (z = 0 at the soles).

    Parameters
    ----------
    params : walkbmi.model.BipedParameters or dict
        The model's parameters (``model.params``).

    Returns
    -------
    numpy.ndarray (14,)
        All angles zero; the base at the standing hip height.

    Examples
    --------
    >>> from walkbmi.viz.stick import standing_configuration
    >>> q = standing_configuration(model.params)
    >>> round(float(q[2]), 4), bool(np.all(q[3:] == 0))
    (0.9275, True)
    """
    from walkbmi.coordinates import IDX, N_Q

    p = params.values if hasattr(params, "values") else params
    q = np.zeros(N_Q)
    q[IDX["z"]] = p["l_thigh"] + p["l_shank"] + p["ankle_height"]
    return q
