"""The study's figures from its rows: success fractions, Wilson intervals, basin radii.

Everything here is a function of the rows table alone (no simulation), so a study run on any
number of workers, or resumed many times, is summarized the same way.
"""
from __future__ import annotations

import math

from walkbmi.robustness.study import CONTROLLERS, CONVERGENCE_RATIO, KINDS

#: the 97.5 % quantile of the standard normal distribution (two-sided 95 %)
Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple:
    """Wilson's score interval for a binomial proportion (Wilson 1927; Newcombe 1998).

    Parameters
    ----------
    successes : int
        Number of successes, ``0 <= successes <= trials``.
    trials : int
        Number of trials, >= 1.
    z : float
        The normal quantile (default: 95 %, two-sided).

    Returns
    -------
    tuple of float
        ``(low, high)``, within [0, 1].

    Raises
    ------
    ValueError
        If ``trials < 1`` or ``successes`` is outside ``[0, trials]``.

    Examples
    --------
    Newcombe's (1998) example 81 of 263:

    >>> from walkbmi.robustness import wilson_interval
    >>> [round(v, 4) for v in wilson_interval(81, 263)]
    [0.2553, 0.3662]
    """
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes} "
                         f"of {trials}")
    p = successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z / (1 + z2 / trials) * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials ** 2))
    # the interval always holds p; at p = 0 or 1 its end is p exactly (round-off aside)
    return (min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half)))


def basin_radius(amplitudes, fractions, level: float):
    """The largest amplitude up to which every amplitude of the ladder has success >= ``level``.

    The ladder is read from its smallest amplitude up and the first amplitude below ``level``
    ends it: a radius, so a larger amplitude that happens to do better does not count.

    Parameters
    ----------
    amplitudes : sequence of float
        The ladder, in increasing order.
    fractions : sequence of float or None
        The success fraction at each amplitude (None: no samples, which ends the ladder).
    level : float
        The required fraction (0.9 for r90, 0.5 for r50).

    Returns
    -------
    float or None
        The radius; None if the smallest amplitude already falls short.

    Examples
    --------
    >>> from walkbmi.robustness import basin_radius
    >>> basin_radius([0.01, 0.02, 0.04], [1.0, 0.5, 0.9], 0.9), basin_radius([0.01], [0.4], 0.5)
    (0.01, None)
    """
    radius = None
    for a, f in zip(amplitudes, fractions):
        if f is None or f < level:
            break
        radius = float(a)
    return radius


def _fraction(cell):
    """Success fraction of a cell's rows (None for none)."""
    return float((cell["outcome"] == "success").mean()) if len(cell) else None


def summarize(rows, study) -> dict:
    """The study's JSON figures from its rows.

    Only the rows of the study's cells count (its amplitudes, indices below ``n``); a cell with
    fewer rows than ``n`` (a run stopped early) is summarized over the rows it has, and
    ``complete`` says whether every cell is full.

    Parameters
    ----------
    rows : pandas.DataFrame
        The rows (:data:`walkbmi.robustness.runner.COLUMNS`).
    study : Study
        The settings.

    Returns
    -------
    dict
        ``amplitudes``; per controller ``c`` in (``xi_star``, ``xi0``): ``success_c`` (fraction
        per amplitude), ``wilson95_c`` (``[low, high]`` per amplitude), ``samples_c`` (rows per
        amplitude), ``mean_steps_survived_c``, for a bilateral study only
        ``converged_bilateral_c`` (the fraction that completed every step and converged,
        violations or not: what a bilateral simulator alone would report, not a success; a
        unilateral walk stops at its first violation, so there it would only repeat
        ``success_c``); ``failure_reasons`` (per controller: failure label -> count, over all
        amplitudes), ``outcomes`` (per controller, per amplitude: outcome -> count),
        ``r90_xi_star``, ``r90_xi0``, ``r50_xi_star``, ``r50_xi0`` (:func:`basin_radius`),
        ``n``, ``steps``, ``seed``, ``contact`` (``"unilateral"`` or ``"bilateral"``),
        ``contact_model`` (:attr:`Study.contact_model`), ``complete``,
        ``seconds_per_sample`` (mean over the rows), ``study`` (the kind), ``unit`` (the
        amplitudes'), ``amplitude`` (what an amplitude is) and ``success_rule``; for a push
        study, ``success_by_direction_c`` (direction -> fraction per amplitude).

    Examples
    --------
    >>> import pandas as pd
    >>> from walkbmi.robustness import Study, summarize
    >>> rows = pd.DataFrame({"controller": ["xi_star", "xi_star", "xi0", "xi0"],
    ...                      "amplitude": [0.01] * 4, "index": [0, 1, 0, 1],
    ...                      "outcome": ["success", "success", "success", "fell"],
    ...                      "status": ["completed", "completed", "completed", "fell"],
    ...                      "failure": ["", "", "", "fell: phase 2: torso below fall height"],
    ...                      "steps_survived": [5, 5, 5, 2], "initial_distance": [0.1] * 4,
    ...                      "final_distance": [1e-4] * 4, "seconds": [1.0] * 4})
    >>> s = summarize(rows, Study(n=2, amplitudes=(0.01,), steps=5))
    >>> s["success_xi_star"], s["success_xi0"], s["r90_xi_star"], s["r50_xi0"]
    ([1.0], [0.5], 0.01, 0.01)
    >>> s["failure_reasons"]["xi0"]
    {'fell: phase 2: torso below fall height': 1}
    >>> s["contact"], "converged_bilateral_xi0" in s
    ('unilateral', False)
    """
    cells = rows[rows["amplitude"].isin(study.amplitudes) & (rows["index"] < study.n)]
    out = {"amplitudes": list(study.amplitudes)}
    complete = True
    reasons, outcomes = {}, {}
    for c in CONTROLLERS:
        mine = cells[cells["controller"] == c]
        fractions, intervals, counts, survived, per_amplitude = [], [], [], [], {}
        bilateral = []
        for a in study.amplitudes:
            cell = mine[mine["amplitude"] == a]
            k, m = int((cell["outcome"] == "success").sum()), len(cell)
            complete = complete and m == study.n
            counts.append(m)
            fractions.append(k / m if m else None)
            intervals.append(list(wilson_interval(k, m)) if m else None)
            survived.append(float(cell["steps_survived"].mean()) if m else None)
            walked = cell["status"] == "completed"
            ratio = cell["final_distance"] / cell["initial_distance"]
            bilateral.append(float((walked & (ratio <= CONVERGENCE_RATIO)).mean()) if m else None)
            per_amplitude[repr(float(a))] = {o: int(v) for o, v in
                                             cell["outcome"].value_counts().sort_index().items()}
        out[f"success_{c}"] = fractions
        out[f"wilson95_{c}"] = intervals
        out[f"samples_{c}"] = counts
        out[f"mean_steps_survived_{c}"] = survived
        if study.bilateral:
            out[f"converged_bilateral_{c}"] = bilateral
        if study.kind == "push" and "push_direction" in mine:
            out[f"success_by_direction_{c}"] = {
                d: [_fraction(group[group["amplitude"] == a]) for a in study.amplitudes]
                for d, group in sorted(mine.groupby("push_direction")) if d}
        failed = mine[mine["outcome"] != "success"]
        reasons[c] = {f: int(v) for f, v in failed["failure"].value_counts().items()}
        outcomes[c] = per_amplitude
    out["failure_reasons"] = reasons
    out["outcomes"] = outcomes
    for level, tag in ((0.9, "r90"), (0.5, "r50")):
        for c in CONTROLLERS:
            out[f"{tag}_{c}"] = basin_radius(study.amplitudes, out[f"success_{c}"], level)
    kind = KINDS[study.kind]
    rule = (f"every step completed and admissible, the final section distance at most "
            f"{CONVERGENCE_RATIO:g} of the first" if kind.converge else
            "every step completed and admissible (survival; no return to the orbit asked)")
    out.update(study=study.kind, unit=kind.unit, amplitude=kind.amplitude, success_rule=rule)
    out.update(n=study.n, steps=study.steps, seed=study.seed, contact=study.contact,
               contact_model=study.contact_model,
               complete=complete,
               seconds_per_sample=float(cells["seconds"].mean()) if len(cells) else None)
    return out
