"""Figures of the model, the gait and the BMI run, drawn on matplotlib ``Figure`` objects.

No pyplot: the figures never touch the caller's backend or pyplot's list of open figures, so
the functions are safe in scripts, stages and notebooks alike::

    model_figure(BipedModel().params, "figures/model.png")
    gait_figure(load_gait(default_gait_path()), "figures/gait.png")
    bmi_history_figure(BMIHistory.load(default_bmi_history_path()), "figures/bmi_rho.png")
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from walkbmi.coordinates import IDX, LEG_JOINTS, LEGS
from walkbmi.viz.portraits import PHASE_COLORS, PHASE_LABELS

#: resolution of the figure files (small committed PNGs that stay legible)
DPI = 100


def save_figure(fig, path, dpi: int = DPI, **kwargs) -> Path:
    """Write ``fig`` to ``path`` (parent folders created), PNGs optimized for size.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
    dpi : int
    **kwargs
        Passed to ``Figure.savefig`` (e.g. ``bbox_inches="tight"``).

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from matplotlib.figure import Figure
    >>> from walkbmi.viz import save_figure
    >>> fig = Figure(figsize=(2, 2))
    >>> _ = fig.add_subplot().plot([0, 1], [1, 0])
    >>> save_figure(fig, Path(tempfile.mkdtemp()) / "line.png").stat().st_size > 0
    True
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".png":
        kwargs.setdefault("pil_kwargs", {"optimize": True})
    fig.savefig(path, dpi=dpi, **kwargs)
    return path


def model_figure(params, path) -> Path:
    """The biped as a 3D stick figure in a mid-stride pose (stance leg red).

    Parameters
    ----------
    params : BipedParameters or dict
        Segment lengths and foot geometry (``BipedModel().params``).
    path : str or Path
        PNG file to write (parent folders created).

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.model import load_parameters
    >>> from walkbmi.viz import model_figure
    >>> model_figure(load_parameters(), Path(tempfile.mkdtemp()) / "model.png").exists()
    True
    """
    from matplotlib.figure import Figure

    from walkbmi.viz.stick import draw, standing_configuration

    q = standing_configuration(params)
    q[IDX["st_hip_pitch"]], q[IDX["sw_hip_pitch"]] = -0.25, 0.35
    q[IDX["sw_knee"]], q[IDX["st_ankle"]] = -0.6, 0.25
    ax = draw(params, q, ax=Figure(figsize=(5, 6)).add_subplot(projection="3d"))
    ax.set_title("walkbmi biped (stance leg red)")
    return save_figure(ax.figure, path, bbox_inches="tight")


def bmi_history_figure(hist, path) -> Path:
    """Spectral radius per BMI iteration: the true ``rho(A(xi^l))`` and the predicted one.

    Parameters
    ----------
    hist : walkbmi.bmi.iteration.BMIHistory
        A BMI run (``rho`` per iterate, ``rho_predicted`` per accepted step).
    path : str or Path
        PNG file to write.

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.bmi import BMIHistory
    >>> from walkbmi.control import default_bmi_history_path
    >>> from walkbmi.viz import bmi_history_figure
    >>> hist = BMIHistory.load(default_bmi_history_path())
    >>> bmi_history_figure(hist, Path(tempfile.mkdtemp()) / "bmi.png").exists()
    True
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 3.5))
    ax = fig.add_subplot()
    ax.plot(range(len(hist.rho)), hist.rho, "o-", label="true rho(A(xi^l))")
    ax.plot(range(1, len(hist.rho)), hist.rho_predicted, "s--", label="predicted rho(Ahat)")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("BMI iteration l")
    ax.set_ylabel("spectral radius")
    ax.set_xticks(range(len(hist.rho)))
    ax.annotate(f"{hist.rho[-1]:.4f}", (len(hist.rho) - 1, hist.rho[-1]), xytext=(-8, 8),
                textcoords="offset points", ha="right", fontsize=8)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, path)


def gait_figure(gait, path, title: str | None = None) -> Path:
    """Joint angles of both legs over one step of a gait, the phases shaded in their colours.

    Parameters
    ----------
    gait : walkbmi.gait.gaitfile.Gait
        Per phase ``t`` (phase time) and ``q`` (N, 14) samples of the orbit.
    path : str or Path
        PNG file to write.
    title : str, optional
        Default: the gait's speed, step length and phase durations.

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.viz import gait_figure
    >>> gait_figure(gait, Path(tempfile.mkdtemp()) / "gait.png").exists()
    True
    """
    from matplotlib.figure import Figure

    t0, ts, qs, spans = 0.0, [], [], []
    for i in (1, 2, 3):
        t = np.asarray(gait.phases[i]["t"], dtype=float)
        ts.append(t0 + t)
        qs.append(np.asarray(gait.phases[i]["q"], dtype=float))
        spans.append((i, t0, t0 + t[-1]))
        t0 += t[-1]
    t, q = np.concatenate(ts), np.degrees(np.concatenate(qs))
    fig = Figure(figsize=(11, 5.6))
    axes = fig.subplots(2, 4, sharex=True)
    for row, leg in zip(axes, LEGS):
        for ax, joint in zip(row, LEG_JOINTS):
            for i, a, b in spans:
                ax.axvspan(a, b, color=PHASE_COLORS[i], alpha=0.15, lw=0,
                           label=PHASE_LABELS[i] if (leg, joint) == (LEGS[0], LEG_JOINTS[0])
                           else None)
            ax.plot(t, q[:, IDX[f"{leg}_{joint}"]], color="k", lw=1.2)
            ax.set_title(f"{'stance' if leg == 'st' else 'swing'} {joint.replace('_', ' ')}",
                         fontsize=9)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("angle (deg)")
    for ax in axes[-1]:
        ax.set_xlabel("time in the step (s)")
    axes[0, 0].legend(fontsize=7, loc="best")
    meta = getattr(gait, "metadata", {}) or {}
    if title is None and "speed_mps" in meta:
        d = meta.get("durations_s", [])
        title = (f"gait over one step: {meta['speed_mps']:.2f} m/s, step "
                 f"{meta.get('step_length_m', float('nan')):.2f} m, phases "
                 + " + ".join(f"{x:.3f}" for x in d) + " s")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)
