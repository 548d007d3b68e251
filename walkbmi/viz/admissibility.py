"""Figures of admissibility (:mod:`walkbmi.hybrid.admissibility`): an impulse's centre of
pressure in the foot triangle, and the contact wrench's margins along the phases of a step.

The quantities come from the one rule (``check_sample``, ``ImpulsiveWrench``); nothing is
recomputed here. Ground coordinates are the world's: x lateral, y forward.
"""
from __future__ import annotations

import numpy as np

from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import Limits, check_sample
from walkbmi.viz.style import offset_spans, shade_phases

#: the quantities of :func:`margin_series`, in their order, with axis labels and units
MARGIN_QUANTITIES = {"min_normal_force_N": ("normal force", "N", 1.0),
                     "friction_ratio": ("friction ratio |F_xy| / F_z", "", 1.0),
                     "cop_margin_m": ("CoP margin inside the support", "mm", 1e3)}


def inset_triangle(vertices, margin: float) -> np.ndarray:
    """The triangle whose edges lie ``margin`` inside those of ``vertices``.

    It is the triangle scaled about its incentre by ``(r - margin) / r``, ``r`` the inradius:
    where a CoP must lie to keep a CoP margin of ``margin``.

    Parameters
    ----------
    vertices : array_like (3, 2)
        The triangle's corners.
    margin : float
        Inward offset of each edge (m); less than the inradius.

    Returns
    -------
    ndarray (3, 2)
        The corners of the inset triangle, in the same order.

    Raises
    ------
    ValueError
        If ``margin`` is not less than the inradius (no point keeps it).

    Examples
    --------
    >>> from walkbmi.viz.admissibility import inset_triangle
    >>> tri = [[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]]   # inradius 1, incentre (1, 1)
    >>> inset_triangle(tri, 0.5)
    array([[0.5, 0.5],
           [2. , 0.5],
           [0.5, 2.5]])
    """
    v = np.asarray(vertices, dtype=float)
    sides = np.array([np.linalg.norm(v[1] - v[2]), np.linalg.norm(v[2] - v[0]),
                      np.linalg.norm(v[0] - v[1])])
    incentre = sides @ v / sides.sum()
    area = 0.5 * abs((v[1, 0] - v[0, 0]) * (v[2, 1] - v[0, 1])
                     - (v[1, 1] - v[0, 1]) * (v[2, 0] - v[0, 0]))
    r = 2 * area / sides.sum()
    if not margin < r:
        raise ValueError(f"margin {margin} m is not less than the inradius {r:.4g} m")
    return incentre + (v - incentre) * (r - margin) / r


def draw_impulse_support(ax, wrench, cop_margin: float | None = None, title: str | None = None):
    """Draw a toe-strike impulse on its foot triangle: the CoP and the normal impulse of each
    foot point (negative: that point would have to be pulled down).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw (ground plane, x lateral, y forward; equal aspect is set).
    wrench : walkbmi.hybrid.ImpulsiveWrench
        A toe strike's (a foot support: heel and two toes).
    cop_margin : float, optional
        Draw the triangle this far (m) inside the foot, where a CoP keeps that margin.
    title : str, optional
        The axes' title; the impact's name and CoP margin by default.

    Returns
    -------
    matplotlib.axes.Axes
        ``ax``.

    Raises
    ------
    ValueError
        If the impulse acts on a point (a heel strike): it has no centre of pressure.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> from walkbmi.hybrid import impulsive_wrench
    >>> from walkbmi.viz.admissibility import draw_impulse_support
    >>> x = np.concatenate([gait.phases[1]["q"][-1], gait.phases[1]["qd"][-1]])
    >>> w = impulsive_wrench(model, hybrid.impacts[1], x)   # the gait's toe strike
    >>> ax = draw_impulse_support(plt.figure().gca(), w, cop_margin=0.015)
    >>> len(ax.texts)                                       # one label per foot point
    3
    >>> plt.close("all")
    """
    if wrench.cop is None:
        raise ValueError(f"{wrench.kind}: a point support has no centre of pressure")
    xy = wrench.support_positions[:, :2]
    ax.fill(*xy.T, fc="0.92", ec="k", lw=1.2, label="foot (heel, right toe, left toe)")
    if cop_margin:
        inner = inset_triangle(xy, cop_margin)
        ax.fill(*inner.T, fc="none", ec="tab:green", ls="--", lw=1,
                label=f"CoP margin {1e3 * cop_margin:.0f} mm")
    names = {"st_h": "heel", "st_rt": "right toe", "st_lt": "left toe"}
    centre = xy.mean(axis=0)
    for name, p, f in zip(wrench.support_points, xy, wrench.point_impulses):
        colour = "tab:blue" if f[2] >= 0 else "tab:red"
        ax.plot(*p, "o", color=colour, ms=7)
        away = (p - centre) / np.linalg.norm(p - centre)
        ax.annotate(f"{names.get(name, name)}\n{f[2]:+.2f} N s", p, p + 0.035 * away,
                    ha="center", va="center", fontsize=8, color=colour)
    if np.all(np.isfinite(wrench.cop)):
        ax.plot(*wrench.cop, "*", color="tab:red", ms=13, label="impulse CoP")
    everything = np.vstack([xy, wrench.cop[None, :]]) if np.all(np.isfinite(wrench.cop)) else xy
    low, high = everything.min(axis=0) - 0.06, everything.max(axis=0) + 0.06
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (lateral) [m]")
    ax.set_ylabel("y (forward) [m]")
    ax.set_title(title or f"{wrench.kind}: CoP margin {1e3 * wrench.cop_margin:.1f} mm",
                 fontsize=10)
    return ax


def margin_series(model, phase: int, qs, lams, limits=0.6) -> dict:
    """The contact wrench's admissibility quantities at each sample of one phase.

    Parameters
    ----------
    model : BipedModel
        The biped.
    phase : int
        The phase (1, 2, 3): it fixes the support.
    qs : array_like (N, 14) or (N, 28)
        Configurations (a state's velocity part is ignored).
    lams : array_like (N, k)
        The phase's constraint forces of equation (4).
    limits : walkbmi.hybrid.admissibility.Limits or float
        As for :func:`walkbmi.hybrid.admissibility.check_sample` (the values do not depend on
        them).

    Returns
    -------
    dict
        ``min_normal_force_N``, ``friction_ratio``, ``cop_margin_m`` -> arrays (N,); the CoP
        margin is nan in phase 1 (a point support has none).

    Examples
    --------
    >>> from walkbmi.viz.admissibility import margin_series
    >>> s = margin_series(model, 2, gait.phases[2]["q"], gait.phases[2]["lam"])
    >>> sorted(s), s["cop_margin_m"].shape == gait.phases[2]["t"].shape
    (['cop_margin_m', 'friction_ratio', 'min_normal_force_N'], True)
    """
    rows = [check_sample(model, phase, np.asarray(q)[:N_Q], lam, limits)
            for q, lam in zip(qs, lams)]
    return {name: np.array([r[name][0] if name in r else np.nan for r in rows])
            for name in MARGIN_QUANTITIES}


def margins_figure(model, phases: dict, limits: Limits, physical: Limits | None = None):
    """Normal force, friction ratio and CoP margin along one step, against the limits.

    Parameters
    ----------
    model : BipedModel
        The biped.
    phases : dict
        Phase (1, 2, 3) -> samples with ``t`` (from the phase's start), ``q`` and ``lam`` (a
        :class:`walkbmi.gait.Gait`'s ``phases``); laid end to end in the order 1, 2, 3.
    limits : walkbmi.hybrid.admissibility.Limits
        The design margins (dashed green).
    physical : walkbmi.hybrid.admissibility.Limits, optional
        The ground's own limits (solid red); ``Limits.physical(0.6)`` by default.

    Returns
    -------
    matplotlib.figure.Figure
        Three panels sharing the time axis, the phases shaded and numbered.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> from walkbmi.gait import GaitOptions
    >>> from walkbmi.viz.admissibility import margins_figure
    >>> fig = margins_figure(model, gait.phases, GaitOptions().limits(model))
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['normal force [N]', 'friction ratio |F_xy| / F_z', 'CoP margin inside the support [mm]']
    >>> plt.close(fig)
    """
    import matplotlib.pyplot as plt

    physical = physical or Limits.physical(0.6)
    durations = [float(phases[i]["t"][-1] - phases[i]["t"][0]) for i in (1, 2, 3)]
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    series = {i: margin_series(model, i, phases[i]["q"], phases[i]["lam"], limits)
              for i in (1, 2, 3)}
    bounds = {"min_normal_force_N": ("normal_force_N", "at least"),
              "friction_ratio": ("friction_ratio", "at most"),
              "cop_margin_m": ("cop_margin_m", "at least")}
    fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    for ax, (name, (label, unit, scale)) in zip(axes, MARGIN_QUANTITIES.items()):
        for i in (1, 2, 3):
            t = starts[i - 1] + phases[i]["t"] - phases[i]["t"][0]
            ax.plot(t, scale * series[i][name], color="k", lw=1.3)
        field, sense = bounds[name]
        ax.axhline(scale * getattr(limits, field), color="tab:green", ls="--", lw=1,
                   label=f"design: {sense} {scale * getattr(limits, field):.4g} {unit}")
        ax.axhline(scale * getattr(physical, field), color="tab:red", lw=1,
                   label=f"ground: {sense} {scale * getattr(physical, field):.4g} {unit}")
        shade_phases(ax, offset_spans(durations), numbers=name == "min_normal_force_N")
        ax.set_ylabel(f"{label} [{unit}]" if unit else label)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xlim(0, starts[-1])
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig
