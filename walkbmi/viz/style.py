"""One look for every figure: the phase colours and names, and the small plotting helpers the
notebooks and figures share (phase shading on a time axis, impact lines, per-phase curves).

Phases are the hybrid model's domains: 1 heel-roll (P1), 2 flat-foot (P2), 3 toe-roll (P3);
"DP" stands for the discrete phases, the impacts (with the relabeling after swing-heel strike).
Only matplotlib axes are touched; nothing here picks a backend or creates a figure.
"""
from __future__ import annotations

import numpy as np

PHASES = (1, 2, 3)
PHASE_NAMES = {1: "heel-roll", 2: "flat-foot", 3: "toe-roll", "DP": "impact"}
PHASE_COLORS = {1: "tab:blue", 2: "tab:green", 3: "tab:orange", "DP": "tab:red"}
PHASE_LABELS = {1: "P1 heel-roll", 2: "P2 flat-foot", 3: "P3 toe-roll", "DP": "DP impact"}
LEG_COLORS = {"st": "tab:red", "sw": "tab:blue"}  # stance and swing leg of stick figures
SHADE_ALPHA = 0.12


def phase_spans(trajectory):
    """Time spans of the segments of a simulated trajectory.

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory
        Any object with ``segments``, each with ``phase`` and a time array ``t``.

    Returns
    -------
    list of tuple
        ``(phase, t_start, t_end)`` per segment, in order.

    Examples
    --------
    >>> from walkbmi.viz.style import phase_spans
    >>> from types import SimpleNamespace as S
    >>> phase_spans(S(segments=[S(phase=1, t=np.array([0.0, 0.1])),
    ...                         S(phase=2, t=np.array([0.1, 0.4]))]))
    [(1, 0.0, 0.1), (2, 0.1, 0.4)]
    """
    return [(seg.phase, float(seg.t[0]), float(seg.t[-1])) for seg in trajectory.segments]


def offset_spans(durations):
    """Time spans of the phases 1, 2, 3 of one step laid end to end from t = 0.

    Parameters
    ----------
    durations : sequence of float or dict
        Durations (T1, T2, T3) in seconds, or ``{phase: duration}``.

    Returns
    -------
    list of tuple
        ``(phase, t_start, t_end)`` for the phases 1, 2, 3.

    Examples
    --------
    >>> from walkbmi.viz.style import offset_spans
    >>> offset_spans([0.5, 1.0, 0.25])
    [(1, 0.0, 0.5), (2, 0.5, 1.5), (3, 1.5, 1.75)]
    """
    T = [durations[i] for i in PHASES] if isinstance(durations, dict) else list(durations)
    ends = np.cumsum(T)
    starts = np.r_[0.0, ends[:-1]]
    return [(i, float(a), float(b)) for i, a, b in zip(PHASES, starts, ends)]


def shade_phases(ax, spans, alpha=SHADE_ALPHA, numbers=False):
    """Shade each phase's span on the x (time or phasing) axis in its phase colour.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axis to draw on.
    spans : iterable of tuple
        ``(phase, start, end)``, e.g. from :func:`phase_spans` or :func:`offset_spans`.
    alpha : float, optional
        Opacity of the shading.
    numbers : bool, optional
        Also write the phase number at the top of each span.

    Returns
    -------
    matplotlib.axes.Axes
        ``ax``.

    Examples
    --------
    >>> from walkbmi.viz.style import offset_spans, shade_phases
    >>> import matplotlib.figure
    >>> ax = matplotlib.figure.Figure().add_subplot()
    >>> _ = shade_phases(ax, offset_spans([0.1, 0.3, 0.1]), numbers=True)
    >>> len(ax.patches), len(ax.texts)
    (3, 3)
    """
    for phase, a, b in spans:
        ax.axvspan(a, b, color=PHASE_COLORS[phase], alpha=alpha, lw=0)
        if numbers:
            ax.text((a + b) / 2, 0.97, f"{phase}", transform=ax.get_xaxis_transform(),
                    ha="center", va="top", fontsize=8, color=PHASE_COLORS[phase])
    return ax


def mark_impacts(ax, trajectory):
    """Draw a dashed vertical line at each impact of a trajectory (heel lift, an identity reset,
    is not an impact and gets none).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axis to draw on (time on x).
    trajectory : walkbmi.hybrid.simulator.Trajectory
        Its ``events`` give the times and kinds.

    Returns
    -------
    matplotlib.axes.Axes
        ``ax``.

    Examples
    --------
    >>> from walkbmi.viz.style import mark_impacts
    >>> import matplotlib.figure
    >>> from types import SimpleNamespace as S
    >>> ax = matplotlib.figure.Figure().add_subplot()
    >>> traj = S(events=[S(kind="toe strike", t=0.06), S(kind="heel lift", t=0.4)])
    >>> len(mark_impacts(ax, traj).lines)
    1
    """
    for e in trajectory.events:
        if e.kind != "heel lift":
            ax.axvline(e.t, color="k", ls="--", lw=0.7)
    return ax


def phase_legend(fig, alpha=0.3, names=None, **kwargs):
    """A figure legend of coloured patches, one per phase 1, 2, 3.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to put the legend on.
    alpha : float, optional
        Opacity of the patches (match the shading).
    names : dict, optional
        Label per phase (default :data:`PHASE_LABELS`).
    **kwargs
        Passed on to ``fig.legend`` (``loc``, ``ncol``, ...).

    Returns
    -------
    matplotlib.legend.Legend

    Examples
    --------
    >>> from walkbmi.viz.style import phase_legend
    >>> import matplotlib.figure
    >>> leg = phase_legend(matplotlib.figure.Figure(), ncol=3)
    >>> [t.get_text() for t in leg.get_texts()]
    ['P1 heel-roll', 'P2 flat-foot', 'P3 toe-roll']
    """
    from matplotlib.patches import Rectangle

    names = names or PHASE_LABELS
    handles = [Rectangle((0, 0), 1, 1, color=PHASE_COLORS[i], alpha=alpha) for i in PHASES]
    return fig.legend(handles, [names[i] for i in PHASES], **kwargs)


def joined_segments(trajectory):
    """Times and states of all segments of a trajectory in one array each, with a NaN row before
    each heel-roll segment so that a line plot does not join the states across the relabeling.

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory
        Segments with ``phase``, ``t`` (n,) and ``x`` (n, 2 n_q).

    Returns
    -------
    t : numpy.ndarray
        Times, NaN at the breaks.
    x : numpy.ndarray
        States, a NaN row at the breaks.

    Examples
    --------
    >>> from walkbmi.viz.style import joined_segments
    >>> from types import SimpleNamespace as S
    >>> seg = lambda p: S(phase=p, t=np.zeros(2), x=np.zeros((2, 4)))
    >>> t, x = joined_segments(S(segments=[seg(1), seg(2), seg(1)]))
    >>> t.shape, x.shape, int(np.isnan(t).sum())
    ((8,), (8, 4), 2)
    """
    ts, xs = [], []
    for seg in trajectory.segments:
        if seg.phase == 1:
            ts.append([np.nan])
            xs.append(np.full((1, seg.x.shape[1]), np.nan))
        ts.append(seg.t)
        xs.append(seg.x)
    return np.concatenate(ts), np.vstack(xs)


def plot_per_phase(ax, series, label=None, **kwargs):
    """Plot one curve per phase, each in its phase colour.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axis to draw on.
    series : dict
        ``{phase: (x, y)}``.
    label : str or callable, optional
        Legend label: a format string with ``{phase}``, ``{name}`` and ``{label}`` fields
        (``label`` being :data:`PHASE_LABELS`), or a function of the phase.
    **kwargs
        Passed on to ``ax.plot`` (line style, width, ...).

    Returns
    -------
    list of matplotlib.lines.Line2D
        One line per phase.

    Examples
    --------
    >>> from walkbmi.viz.style import PHASE_COLORS, PHASES, plot_per_phase
    >>> import matplotlib.figure
    >>> ax = matplotlib.figure.Figure().add_subplot()
    >>> lines = plot_per_phase(ax, {i: ([0, 1], [i, i]) for i in PHASES}, label="phase {phase}")
    >>> [ln.get_color() for ln in lines] == [PHASE_COLORS[i] for i in PHASES]
    True
    >>> lines[0].get_label()
    'phase 1'
    """
    lines = []
    for phase, (x, y) in series.items():
        if callable(label):
            lab = label(phase)
        elif label is not None:
            lab = label.format(phase=phase, name=PHASE_NAMES[phase], label=PHASE_LABELS[phase])
        else:
            lab = None
        lines += ax.plot(x, y, color=PHASE_COLORS[phase], label=lab, **kwargs)
    return lines
