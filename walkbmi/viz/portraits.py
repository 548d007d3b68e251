"""The paper's Fig. 2 (phase portraits of the torso Euler angles over many steps) and the decay
of the distance to the orbit on the Poincare section.

Coordinates are the simulator's: each step in the stance-leg frame (after every step the state
is mirrored and the legs relabeled), so the periodic orbit is one closed curve. The discrete
phases ("DP", the impacts with the relabeling) are drawn as straight jumps from the pre- to the
post-impact state, as in the paper's figure.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from walkbmi.coordinates import IDX, N_Q
from walkbmi.viz.style import PHASE_COLORS, PHASE_LABELS  # noqa: F401 (also re-exported here)

ANGLES = ("yaw", "roll", "pitch")


def phase_portraits(trajectory, path=None, title: str = "", axes=None):
    """Angle (deg) against rate (deg/s) of torso yaw, roll and pitch for every segment of a
    :class:`walkbmi.hybrid.simulator.Trajectory`, coloured by phase.

    The impacts (events other than the heel lift) are drawn as straight jumps from the pre- to
    the post-impact state.

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory
        A simulated walk (its ``segments`` and ``events``).
    path : str or Path, optional
        Write the figure there as a PNG.
    title : str
        Figure title.
    axes : sequence of three matplotlib.axes.Axes, optional
        Draw on these (yaw, roll, pitch); a new 1 x 3 figure when None.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import matplotlib.figure
    >>> from walkbmi.control import xi0
    >>> from walkbmi.control.rollout import Rollout
    >>> from walkbmi.viz.portraits import phase_portraits
    >>> traj = Rollout(orbit.closed_loop).simulate(orbit.x_star, xi0(), n_steps=1,
    ...                                           check_admissibility=False)
    >>> axes = matplotlib.figure.Figure().subplots(1, 3)
    >>> fig = phase_portraits(traj, title="one step", axes=axes)
    >>> [len(ax.lines) for ax in axes]       # 3 segments and 2 impacts in each
    [5, 5, 5]
    """
    import matplotlib.pyplot as plt  # the caller's backend is left alone

    if axes is None:
        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    else:
        fig = axes[0].figure
    seen = set()
    for ax, name in zip(axes, ANGLES):
        j = IDX[name]
        for seg in trajectory.segments:
            lab = PHASE_LABELS[seg.phase] if (name, seg.phase) not in seen else None
            seen.add((name, seg.phase))
            ax.plot(np.degrees(seg.x[:, j]), np.degrees(seg.x[:, N_Q + j]), lw=0.7,
                    color=PHASE_COLORS[seg.phase], label=lab)
        for k, ev in enumerate(e for e in trajectory.events if e.source != 2):
            ax.plot(np.degrees([ev.x_minus[j], ev.x_plus[j]]),
                    np.degrees([ev.x_minus[N_Q + j], ev.x_plus[N_Q + j]]), lw=0.5,
                    color=PHASE_COLORS["DP"], label=PHASE_LABELS["DP"] if k == 0 else None)
        ax.set_xlabel(f"torso {name} (deg)")
        ax.set_ylabel(f"torso {name} rate (deg/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig


def decay_plot(runs: dict, path=None, ax=None):
    """Distance to the fixed point on the section per step (log scale) for each labelled run.

    Parameters
    ----------
    runs : dict
        ``{label: (distances, rho)}``: the distances per step and, unless None, a spectral
        radius whose slope ``d_0 rho^k`` is drawn dashed next to them.
    path : str or Path, optional
        Write the figure there as a PNG.
    ax : matplotlib.axes.Axes, optional
        Draw on this axis; a new figure's when None.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import matplotlib.figure
    >>> from walkbmi.viz.portraits import decay_plot
    >>> ax = matplotlib.figure.Figure().add_subplot()
    >>> d = 1e-3 * 0.9 ** np.arange(10)
    >>> fig = decay_plot({"xi0": (d, 0.9), "no slope": (d / 2, None)}, ax=ax)
    >>> [ln.get_label() for ln in ax.lines]
    ['xi0', '0.001 x 0.9000^k', 'no slope']
    """
    import matplotlib.pyplot as plt  # the caller's backend is left alone

    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4))
    else:
        fig = ax.figure
    for label, (d, rho) in runs.items():
        d = np.asarray(d, dtype=float)
        line, = ax.semilogy(np.arange(len(d)), d, "o-", ms=2, lw=1, label=label)
        if rho is not None and len(d):
            k = np.arange(len(d))
            ax.semilogy(k, d[0] * rho ** k, "--", lw=0.8, color=line.get_color(),
                        label=f"{d[0]:.2g} x {rho:.4f}^k")
    ax.set_xlabel("step k")
    ax.set_ylabel("|sigma(x_k) - sigma(x*)|  (section coordinates)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig
