"""From nothing to a verified gait file: collocation -> polish -> exact samples -> verification."""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from walkbmi.jsonable import jsonable

from walkbmi.coordinates import N_Q
from walkbmi.gait.gaitfile import FORMAT, Gait
from walkbmi.gait.guess import guess_from_gait
from walkbmi.gait.nlp import GaitOptions, GaitSolveError, gait_nlp
from walkbmi.gait.polish import (PolishError, guard_time, leg_flows, nlp_inputs, phase_flow,
                                 polish_periodic, segment_cuts)
from walkbmi.gait.verify import verify_gait
from walkbmi.hybrid.admissibility import Limits, Violation, check_segment
from walkbmi.hybrid.impulses import impulsive_wrench
from walkbmi.hybrid.simulator import HybridModel

SAMPLES_PER_PHASE = 61


class GaitVerificationError(RuntimeError):
    """The optimized gait failed its independent re-simulation check.

    Raised by :func:`make_gait` when the hybrid simulator, started from the polished orbit
    under its inputs, does not complete a step or does not return to the start within 1e-4.

    Examples
    --------
    >>> from walkbmi.gait import GaitVerificationError
    >>> issubclass(GaitVerificationError, RuntimeError)
    True
    """


def exact_samples(hybrid, starts, inputs, T2, n=SAMPLES_PER_PHASE, legs=None, durations=None):
    """Dense samples of the exact orbit per phase, the durations and the heel-lift threshold.

    With ``legs`` (the polish's shooting legs) each leg is integrated from its own polished
    start, so the error of an unstable open-loop flow does not grow along a whole phase; the
    samples then jump at the legs' joints by at most the polish's residual.

    Parameters
    ----------
    hybrid : HybridModel
        The hybrid model.
    starts : dict
        Phase -> 28-state at the start of the phase on the exact orbit.
    inputs : dict
        Phase -> ``u(t)`` of phase time.
    T2 : float
        Duration of phase 2 (it ends at a fixed time; its end fixes the heel-lift threshold).
    n : int
        Samples per phase.
    legs : dict, optional
        Phase -> list of ``(phase time, state)`` where its legs start (``leg_starts`` of
        :func:`walkbmi.gait.polish.polish_periodic`); default one leg per phase, from
        ``starts``.
    durations : sequence of 3 float, optional
        The collocation's phase durations, which bound each phase's time to its guard
        (:func:`walkbmi.gait.polish.guard_time`).

    Returns
    -------
    phases : dict
        Phase -> dict ``t``, ``q``, ``qd``, ``u``, ``lam`` as in :class:`Gait`.
    durations : ndarray, shape (3,)
        Phase durations (s).
    theta : float
        Heel-lift threshold (theta at the end of phase 2).
    """
    phases, ends = {}, []
    theta = None
    for i in (1, 2, 3):
        T = None if durations is None else durations[i - 1]
        if legs is None:
            xe, te, sol = phase_flow(hybrid, i, starts[i], inputs[i],
                                     duration=T2 if i == 2 else None, dense=True,
                                     max_time=guard_time(T))
            t = np.linspace(0.0, te, n)
            x = sol.sol(t).T
        else:
            pieces = leg_flows(hybrid, i, legs[i], inputs[i], T2, duration=T)
            te, xe = pieces[-1][1], pieces[-1][3]
            t = np.linspace(0.0, te, n)
            x = _sample_legs(pieces, t)
        x[-1] = xe
        u = np.array([inputs[i](tt) for tt in t])
        lam = np.array([hybrid.domains[i].dynamics(xx[:N_Q], xx[N_Q:], uu)[1]
                        for xx, uu in zip(x, u)])
        phases[i] = {"t": t, "q": x[:, :N_Q], "qd": x[:, N_Q:], "u": u, "lam": lam}
        ends.append(te)
        if i == 2:
            theta = hybrid.guards[2].measure(xe)  # the heel-lift guard's threshold
    return phases, np.array(ends), theta


def _sample_legs(pieces, t):
    """States at phase times ``t`` from the legs' dense solutions (each time in its leg)."""
    starts = np.array([p[0] for p in pieces])
    k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(pieces) - 1)
    return np.array([pieces[j][2].sol(tt - pieces[j][0]) for j, tt in zip(k, t)])


def make_gait(model, opts: GaitOptions | None = None, progress=None, log=print,
              guess=None) -> Gait:
    """Optimize, polish and verify a gait; returns it (does not write it).

    Collocation (:func:`solve_gait`), Newton polish of the collocation's start states to an
    exact periodic orbit of the hybrid model under the collocation's inputs, dense samples of
    that orbit, and its re-simulation by :func:`verify_exact` against the design margins
    (:meth:`GaitOptions.limits`). The polish moves the forces and impulses by the collocation's
    discretization error, and between the collocation points the exact orbit's forces follow the
    input the points do not see; if a margin is lost, the NLP is solved again (warm-started)
    with 1.5 times the shortfall added to it, and at least :data:`MARGIN_STEP_FLOOR`
    (:func:`resolve_extra_margins`), and, once a margin of the forces inside a phase was lost
    (:data:`PHASE_MARGINS`), with the conditions checked between the points too, in the phases
    that lost it (:func:`resolve_between_checks`), up to :data:`MARGIN_ATTEMPTS` solves. The
    solves share the solver built for the first (:func:`walkbmi.gait.nlp.gait_nlp`: the margins
    are parameters of the built NLP, and so are the speed and the step bounds), those with the
    points between one built for them. A :class:`Gait` warm start on the same collocation mesh
    also lends its reserve (:func:`inherited_margins`): the first solve asks, for each margin,
    at least the extra the warm start's last polished solve asked for, since a neighbouring
    speed's polish loses about as much. If IPOPT or the polish fails on a first solve with a
    lent reserve, the NLP is solved again with the options' own margins; a margin re-solve is
    polished only as the first solve was, and may take :data:`MARGIN_RESOLVE_MAX_ITER` IPOPT
    iterations; if IPOPT, that polish or the re-simulation fails, the attempts end there. Of the
    solves that polished, the one with the smallest :func:`relative_shortfall` is returned,
    among those that keep the ground's own limits (``verification["physically_admissible"]``) if
    any do. The attempts are recorded in ``metadata["margin_attempts"]`` (each with its
    ``extra_margins``, ``between_checks`` per phase and ``seconds``; a failed one with its
    ``error`` and no ``shortfall``; ``metadata["margin_attempt_kept"]`` is the index of the one
    returned); a gait that still lacks a margin is returned with ``verification["admissible"]``
    false and its violations listed.

    Parameters
    ----------
    model : BipedModel
        The biped.
    opts : GaitOptions, optional
        NLP parameters; the defaults (0.8 m/s) when omitted.
    progress : callable, optional
        Called with (iteration, objective) at every IPOPT iteration.
    log : callable
        Receives one line of text per step (IPOPT summary, polish residuals).
    guess : Gait or GaitSolution, optional
        Warm start, e.g. the gait of a nearby speed (:func:`walkbmi.gait.guess.guess_from_gait`
        makes a :class:`Gait` one); the built-in kinematic guess otherwise. Every solve,
        the margin re-solves included, starts from it, but those with the points between,
        which start from the exact orbit polished before the first of them; a
        :class:`Gait`'s polish on shooting legs (``metadata["polish"]["leg_intervals"]``) is
        tried first, and its margin reserve is the first solve's (above).

    Returns
    -------
    Gait
        The gait with its metadata (see :mod:`walkbmi.gait.gaitfile`); write it with
        :func:`save_gait`.

    Raises
    ------
    GaitSolveError
        The request is infeasible, or IPOPT failed (status and worst constraint group in the
        message).
    GaitVerificationError
        The re-simulated step does not complete or is not periodic to 1e-4.

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions, make_gait
    >>> gait = make_gait(model, GaitOptions(speed=0.8))  # doctest: +SKIP
    >>> gait.metadata["verification"]["periodicity_error"] < 1e-4  # doctest: +SKIP
    True

    (skipped: the whole stage takes 1-2 minutes.) Infeasible requests fail before IPOPT:

    >>> make_gait(model, GaitOptions(speed=0.1), log=lambda line: None)
    Traceback (most recent call last):
    ...
    walkbmi.gait.nlp.GaitSolveError: infeasible request: 0.1 m/s needs a step of ...
    """
    opts = opts or GaitOptions()
    t0 = time.perf_counter()
    limits = opts.limits(model)
    attempts = []
    # the polish starts with the shooting legs that worked for the warm start's gait, and a
    # re-solve with those that worked the first time (whole phases fail for a human-like gait,
    # at a minute or more each time)
    start = None
    own = opts
    if isinstance(guess, Gait):
        start = (guess.metadata.get("polish") or {}).get("leg_intervals")
        opts = dataclasses.replace(opts, extra_margins=inherited_margins(opts, guess))
        guess = guess_from_gait(guess)
    # built once (or kept from this thread's last gait of the same structure): the re-solves
    # change its margins, the library's next speed its speed and step bounds
    nlp = gait_nlp(model, opts, guess=guess)
    gait = best = None  # the last polished gait; ((breaks the ground's limits, largest
    # relative shortfall), gait, index)
    for attempt in range(1, MARGIN_ATTEMPTS + 1):
        t_attempt = time.perf_counter()

        def record(**entry):  # what this solve asked, what it lacks, and what it cost
            attempts.append({"extra_margins": dict(opts.extra_margins),
                             "between_checks": list(opts.between_per_phase()), **entry,
                             "seconds": time.perf_counter() - t_attempt})

        try:  # a re-solve is polished only as the first solve was (legs of one interval
            # took many minutes on a re-solve at 0.5 m/s, and then failed)
            made = _solve_and_polish(model, nlp, opts, progress, log,
                                     start=gait.metadata["polish"]["leg_intervals"]
                                     if gait is not None else start,
                                     only_start=gait is not None,
                                     max_iter=MARGIN_RESOLVE_MAX_ITER if gait is not None
                                     else None)
        except (PolishError, GaitSolveError) as exc:
            record(shortfall=None, error=f"{type(exc).__name__}: {exc}")
            if gait is not None:  # a re-solve failed (IPOPT or the polish): keep the best
                log(f"{exc}: keeping the best gait so far")
                break
            if opts.extra_margins == own.extra_margins:
                raise
            # the reserve lent by the warm start asked more than this speed can keep (the
            # human-like 1.4 m/s gait from 1.3 m/s: the polish did not reach its toe strike)
            log(f"{exc}: again without the warm start's margin reserve")
            opts = own
            made = _solve_and_polish(model, nlp, opts, progress, log, start=start)
        v = made.metadata["verification"]
        if v["status"] != "completed" or v["periodicity_error"] > 1e-4:
            why = (f"re-simulated step: status {v['status']!r} ({v['reason']}), periodicity "
                   f"error {v['periodicity_error']:.2e} (limit 1e-4)")
            if best is None:
                raise GaitVerificationError(why)
            record(shortfall=None, error=f"GaitVerificationError: {why}")
            log(f"{why}: keeping the best gait so far")
            break
        gait = made
        lost = margin_shortfall(v, limits)
        record(shortfall=lost, leg_intervals=gait.metadata["polish"]["leg_intervals"])
        # a solve that keeps the ground's own limits ranks before any that breaks them (the
        # human-like 0.5 m/s gait's re-solve lacked less of its margins than its first solve
        # did, relatively, but pushed a friction ratio to 0.748 against mu = 0.6)
        worst = (not v["physically_admissible"], relative_shortfall(lost, limits))
        if best is None or worst < best[0]:
            best = (worst, gait, len(attempts) - 1)
        if not lost:
            break
        if attempt == MARGIN_ATTEMPTS:
            log(f"the polish lost margins {lost}; that was the last of {MARGIN_ATTEMPTS} "
                "solves (MARGIN_ATTEMPTS)")
            break
        log(f"the polish lost margins {lost}: re-solving with them added (attempt "
            f"{attempt + 1})")
        # once a force margin inside a phase was lost, the conditions checked between the
        # collocation points too, in the phases that lost it (another NLP, built once: the
        # later re-solves reuse it); and what was lost added with a 50 % reserve, from the
        # same initial guess (a warm start from this solution converged to a gait whose
        # polish stalled at 7e-3)
        between = resolve_between_checks(opts, v, lost)
        extra = resolve_extra_margins(opts, v, lost, between)
        if between != opts.between_per_phase():
            # from the exact orbit just polished: from the initial guess, the human-like 0.9 m/s
            # gait's re-solve with the points between ran out of its 400 iterations (307 s);
            # from its polished orbit it converged in 67
            guess = guess_from_gait(gait)
        opts = dataclasses.replace(opts, extra_margins=extra, between_checks=between)
        nlp = gait_nlp(model, opts, guess=guess)
    _, gait, kept = best
    gait.metadata["margin_attempts"] = attempts
    gait.metadata["margin_attempt_kept"] = kept
    gait.metadata["total_seconds"] = time.perf_counter() - t0
    return gait


#: the most NLP solves of one gait: the first and the re-solves with the margins the polish
#: lost added (see :func:`make_gait`). Four since the re-solves check between the points only
#: in the phases that lost a margin: the human-like 0.7 m/s gait's third solve was 0.14 mm short
#: of the toe strike's impulse CoP margin, its fourth kept every margin
MARGIN_ATTEMPTS = 4

#: :attr:`GaitOptions.between_checks <walkbmi.gait.GaitOptions>` of the margin re-solves: the
#: polish's exact orbit follows the input between the collocation points, and there it broke
#: the margins the points kept. The human-like 0.5 m/s gait's first solve kept a CoP margin of
#: 14.4 mm at the points of its toe roll and 9.4 mm between them; a re-solve with 1.5 times that
#: shortfall reached a friction ratio of 0.76 between points where the points held 0.485 (the
#: input swings from 150 to -45 N m in the heel roll's first interval).
RESOLVE_BETWEEN_CHECKS = 1

#: a phase margin (:data:`PHASE_MARGINS`) -> the quantity that :func:`check_segment
#: <walkbmi.hybrid.admissibility.check_segment>` names when a phase's forces break it
PHASE_MARGIN_QUANTITY = {"normal_force_N": "min_normal_force_N",
                         "friction_ratio": "friction_ratio", "cop_margin_m": "cop_margin_m"}

#: the quantities of a phase's samples whose violations the verification reports by phase
#: (``verification["violation_phases"]``)
SEGMENT_QUANTITIES = (*PHASE_MARGIN_QUANTITY.values(), "swing_clearance_m",
                      "stance_heel_clearance_m")

#: the margins of the forces inside a phase, which a re-solve checks between the collocation
#: points once one of them was lost (the impulses' and the release's are taken at the impacts:
#: the human-like 0.8 m/s gait lacked 1.2e-5 m/s of the released toes' separation speed, and
#: its re-solve with the points between, from the built-in guess, did not converge in
#: :data:`MARGIN_RESOLVE_MAX_ITER` iterations)
PHASE_MARGINS = ("normal_force_N", "friction_ratio", "cop_margin_m")

#: IPOPT iterations a margin re-solve may take (the first solve has the options' ``max_iter``):
#: a re-solve starts from the first solve's initial guess with a few millimetres more margin.
#: In the human-like library the re-solves that converged took 49-276 iterations; the one that
#: did not (0.5 m/s, asked a friction ratio of 0.128) ran out 1000 in 318 s, the longest task
#: of the library. A capped re-solve that fails keeps the best gait so far, as any failed
#: re-solve does.
MARGIN_RESOLVE_MAX_ITER = 400

#: the least a margin re-solve adds to a margin the polish lost (on top of 1.5 times the
#: shortfall; about 3 % of the design margin): in the human-like library 1.5 times a shortfall
#: of 1e-4 of a margin was lost again, and three solves ended 0.06 mm/s short of a released
#: toe's separation speed, or 0.01 mm of the toe-strike impulse's CoP margin
MARGIN_STEP_FLOOR = {"normal_force_N": 3.0, "friction_ratio": 0.015, "cop_margin_m": 0.0005,
                     "impulse_friction_ratio": 0.015, "impulse_cop_margin_m": 0.0005,
                     "separation_mps": 0.0006}


def resolve_between_checks(opts: GaitOptions, report: dict, lost: dict) -> tuple:
    """The per-phase :attr:`GaitOptions.between_checks` of the re-solve after a polish that
    lost ``lost`` (:func:`margin_shortfall`): at least :data:`RESOLVE_BETWEEN_CHECKS` in every
    phase whose forces broke a lost :data:`PHASE_MARGINS` margin (``report["violation_phases"]``;
    every phase if the report does not say which), the solve's own elsewhere.

    In the phases that lost nothing the points between are left out: the human-like 0.7 m/s
    gait lost 6.3 mm of CoP margin in its toe roll only, and its re-solve with the points
    between in every phase took 316 IPOPT iterations (222-267 s, the polish included), against
    85 (69 s) with them in the toe roll only; at 0.6 m/s, 191 (155 s) against 37 (46 s). Both
    kept every margin.

    Parameters
    ----------
    opts : GaitOptions
        The options of the solve that was polished.
    report : dict
        Its verification (:func:`verify_exact`).
    lost : dict
        What it lacks of each margin.

    Returns
    -------
    tuple of 3 int

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions
    >>> from walkbmi.gait.generate import resolve_between_checks
    >>> report = {"violation_phases": {"cop_margin_m": [3]}}
    >>> resolve_between_checks(GaitOptions(), report, {"cop_margin_m": 0.006})
    (0, 0, 1)
    >>> resolve_between_checks(GaitOptions(), report, {"separation_mps": 1e-4})  # at an impact
    (0, 0, 0)
    >>> resolve_between_checks(GaitOptions(between_checks=(1, 0, 0)), {},
    ...                        {"friction_ratio": 0.01})  # phases unknown: all of them
    (1, 1, 1)
    """
    per = list(opts.between_per_phase())
    phases = set()
    for name in set(lost) & set(PHASE_MARGINS):
        phases |= _phases_that_lost(report, name) or {1, 2, 3}
    for i in phases:
        per[i - 1] = max(per[i - 1], RESOLVE_BETWEEN_CHECKS)
    return tuple(per)


def resolve_extra_margins(opts: GaitOptions, report: dict, lost: dict, between) -> dict:
    """The extra margins of the re-solve after a polish that lost ``lost``
    (:func:`margin_shortfall`): each lost margin grows by 1.5 times its shortfall, and at
    least its :data:`MARGIN_STEP_FLOOR`; but once a solve checked some phases between the
    collocation points, a force margin it lost only in phases it did not check there, and that
    the re-solve does (``between``, :func:`resolve_between_checks`), grows by its floor only.

    That loss is not the collocation's discretization error, which the 50 % reserve is for: the
    points between take it, and the first loss's reserve already holds the gait back. The
    human-like 0.5 m/s gait's first re-solve with them in its toe roll only reached a friction
    ratio of 0.763 in its heel roll, and the next re-solve, asking 1.5 times that shortfall (a
    friction ratio of 0.105 where the design's is 0.5), did not converge in 400 iterations. The
    first loss keeps its 1.5 times: with the floor only there too, the human-like library kept
    every margin at 7 of 10 speeds against 8 (the neighbours inherit smaller reserves,
    :func:`inherited_margins`, and lost the toe strike's impulse margins).

    Parameters
    ----------
    opts : GaitOptions
        The options of the solve that was polished (its ``extra_margins``).
    report : dict
        Its verification (:func:`verify_exact`): ``violation_phases``.
    lost : dict
        What it lacks of each margin.
    between : tuple of 3 int
        The re-solve's per-phase :attr:`GaitOptions.between_checks`.

    Returns
    -------
    dict
        The re-solve's ``extra_margins``.

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions
    >>> from walkbmi.gait.generate import resolve_extra_margins
    >>> opts = GaitOptions(extra_margins={"cop_margin_m": 0.001})
    >>> report = {"violation_phases": {"cop_margin_m": [3]}}
    >>> lost = {"cop_margin_m": 0.006, "impulse_cop_margin_m": 0.002}
    >>> extra = resolve_extra_margins(opts, report, lost, (0, 0, 1))  # the first loss
    >>> round(extra["cop_margin_m"], 4), round(extra["impulse_cop_margin_m"], 4)
    (0.01, 0.003)
    >>> checked = GaitOptions(extra_margins=extra, between_checks=(0, 0, 1))
    >>> heel = {"violation_phases": {"friction_ratio": [1]}}
    >>> resolve_extra_margins(checked, heel, {"friction_ratio": 0.26}, (1, 0, 1))["friction_ratio"]
    0.015
    >>> round(resolve_extra_margins(checked, report, lost, (0, 0, 1))["cop_margin_m"], 4)
    0.019
    """
    before = opts.between_per_phase()
    extra = dict(opts.extra_margins)
    for name, short in lost.items():
        grow = max(1.5 * short, MARGIN_STEP_FLOOR[name])
        phases = _phases_that_lost(report, name)
        if phases and any(before) and all(before[i - 1] == 0 < between[i - 1] for i in phases):
            grow = MARGIN_STEP_FLOOR[name]
        extra[name] = extra.get(name, 0.0) + grow
    return extra


def _phases_that_lost(report: dict, name: str) -> set:
    """The phases whose forces broke the :data:`PHASE_MARGINS` margin ``name`` by a verification
    ``report``'s ``violation_phases`` (empty: another margin, or a report that names none)."""
    if name not in PHASE_MARGINS:
        return set()
    return set((report.get("violation_phases") or {}).get(PHASE_MARGIN_QUANTITY[name], ()))


def relative_shortfall(lost: dict, limits) -> float:
    """The largest shortfall of :func:`margin_shortfall`'s ``lost`` as a fraction of its
    margin (0: every margin kept); :func:`make_gait` keeps the solve where it is smallest.

    Parameters
    ----------
    lost : dict
        Margin name -> shortfall.
    limits : walkbmi.hybrid.admissibility.Limits
        The margins asked for.

    Returns
    -------
    float

    Examples
    --------
    >>> from walkbmi.gait.generate import relative_shortfall
    >>> from walkbmi.hybrid.admissibility import Limits
    >>> lim = Limits(cop_margin_m=0.015, friction_ratio=0.5)
    >>> relative_shortfall({"cop_margin_m": 0.003, "friction_ratio": 0.05}, lim)
    0.2
    >>> relative_shortfall({}, lim)
    0.0
    """
    return max((short / max(abs(getattr(limits, name)), 1e-12) for name, short in lost.items()),
               default=0.0)


def inherited_margins(opts: GaitOptions, guess: Gait) -> dict:
    """``opts.extra_margins`` raised to the extra margins of ``guess``'s last polished solve.

    A warm start from a neighbouring speed's gait on the same collocation mesh lends the
    reserve its polish needed, so the first solve does not lose what the neighbour's first
    solve lost (see :func:`make_gait`). A gait on another mesh lends nothing: the polish moves
    the collocation's state by its discretization error, which the mesh sets (the human-like
    0.5 m/s gait, lent the 0.6 m/s one's reserve, lost 32 mm of the toe-strike impulse's CoP
    margin).

    Parameters
    ----------
    opts : GaitOptions
        The options of the gait to make.
    guess : Gait
        The warm start; its ``metadata["margin_attempts"]`` (if any) records what each of its
        solves asked; the last one whose polish converged lends its margins.

    Returns
    -------
    dict
        Margin name -> extra margin, the larger of the two for each name.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from walkbmi.gait import GaitOptions
    >>> from walkbmi.gait.generate import inherited_margins
    >>> neighbour = SimpleNamespace(metadata={"options": {"intervals": [8, 10, 6]},
    ...                                       "margin_attempts": [
    ...     {"extra_margins": {"cop_margin_m": 0.001}, "shortfall": {"separation_mps": 1e-5}},
    ...     {"extra_margins": {"cop_margin_m": 0.001, "separation_mps": 0.0006},
    ...      "shortfall": {}}]})
    >>> inherited_margins(GaitOptions(), neighbour)
    {'cop_margin_m': 0.001, 'impulse_cop_margin_m': 0.001, 'separation_mps': 0.0006}
    >>> inherited_margins(GaitOptions(intervals=(10, 16, 12)), neighbour)  # another mesh
    {'cop_margin_m': 0.001, 'impulse_cop_margin_m': 0.001}
    """
    extra = dict(opts.extra_margins)
    if list((guess.metadata or {}).get("options", {}).get("intervals", ())) != \
            list(opts.intervals):
        return extra  # another mesh: its polish loses other amounts
    polished = [a for a in (guess.metadata or {}).get("margin_attempts") or []
                if a.get("shortfall") is not None]  # the solves whose polish converged
    if polished:
        for name, value in polished[-1]["extra_margins"].items():
            extra[name] = max(extra.get(name, 0.0), float(value))
    return extra

#: collocation intervals per shooting leg when the polish on whole phases fails, tried in turn
#: (:func:`walkbmi.gait.polish.segment_cuts`): measured on the human-like 0.7 m/s gait, legs of
#: two intervals diverged from 5.9e-3 and legs of one converged to 1.8e-8 in 12 s
POLISH_LEG_INTERVALS = (2, 1)


def margin_shortfall(report: dict, limits) -> dict:
    """How much of each design margin a verified gait lacks (empty: it keeps them all).

    Parameters
    ----------
    report : dict
        :func:`verify_exact`'s figures.
    limits : walkbmi.hybrid.admissibility.Limits
        The margins asked for.

    Returns
    -------
    dict
        Margin name (as in :class:`walkbmi.gait.GaitOptions`'s ``extra_margins``) -> the
        positive amount it falls short by.

    Examples
    --------
    >>> from walkbmi.gait.generate import margin_shortfall
    >>> from walkbmi.hybrid.admissibility import Limits
    >>> report = {"min_normal_force_N": 90.0, "max_friction_ratio": 0.4,
    ...           "min_cop_margin_m": 0.02, "impacts": {}}
    >>> margin_shortfall(report, Limits(normal_force_N=100.0, friction_ratio=0.5))
    {'normal_force_N': 10.0}
    """
    out = {}

    def short(name, value, limit, sense=+1):
        gap = sense * (limit - value)
        if value is not None and gap > 0:
            out[name] = max(out.get(name, 0.0), float(gap))

    short("normal_force_N", report["min_normal_force_N"], limits.normal_force_N)
    short("friction_ratio", report["max_friction_ratio"], limits.friction_ratio, -1)
    short("cop_margin_m", report["min_cop_margin_m"], limits.cop_margin_m)
    for impact in report["impacts"].values():
        short("impulse_friction_ratio", impact["impulse_friction_ratio"],
              limits.impulse_friction_ratio, -1)
        if impact["impulse_cop_margin_m"] is not None:
            short("impulse_cop_margin_m", impact["impulse_cop_margin_m"],
                  limits.impulse_cop_margin_m)
        for name, vz in impact.items():
            if name.endswith("_separation_velocity_mps"):
                short("separation_mps", vz, limits.separation_mps)
    return out


def _solve_and_polish(model, nlp, opts, progress, log, start=None, only_start=False,
                      max_iter=None):
    """One solve of ``nlp`` with ``opts``' extra margins, its polish to an exact orbit and the
    orbit's verification; the polish tries whole phases, then legs of
    :data:`POLISH_LEG_INTERVALS` (from ``start`` on, when given: the collocation intervals per
    leg that worked before; only ``start`` with ``only_start``)."""
    t0 = time.perf_counter()
    sol = nlp.solve(opts.extra_margins, progress=progress, max_iter=max_iter)
    log(f"IPOPT: {sol.stats['return_status']} in {sol.stats['iter_count']} iterations, "
        f"{sol.stats['solve_seconds']:.1f} s"
        + (" (the built solver, new margins)" if sol.stats["solver_reused"] else ""))
    hybrid = HybridModel(model)
    collocation_check = verify_gait(hybrid, sol)
    starts = {i: np.concatenate([sol.phases[i]["q"][0], sol.phases[i]["qd"][0]])
              for i in (1, 2, 3)}
    inputs = nlp_inputs(sol)
    report = (lambda it, r: log(f"polish {it}: residual {r:.2e}"))
    failure = None
    # whole phases first; shorter shooting legs when that fails, or when one step from the
    # polished start amplifies the residual past the verification's 1e-4 (an unstable flow)
    variants = (None, *POLISH_LEG_INTERVALS)
    if start in variants:
        variants = (start,) if only_start else variants[variants.index(start):]
    for k in variants:
        if failure is not None:
            log(f"{failure}; again with a leg every {k} collocation intervals")
        t1 = time.perf_counter()
        try:
            pol = polish_periodic(hybrid, starts, inputs, sol.durations[1], progress=report,
                                  durations=sol.durations,
                                  cuts=None if k is None else segment_cuts(sol, k))
        except PolishError as exc:
            failure = exc
            continue
        gait = _exact_gait(model, hybrid, opts, sol, pol, inputs, time.perf_counter() - t1,
                           collocation_check)
        gait.metadata["polish"]["leg_intervals"] = k
        v = gait.metadata["verification"]
        if k is None and v["status"] == "completed" and v["periodicity_error"] > 1e-4:
            failure = (f"one re-simulated step ends {v['periodicity_error']:.1e} from its "
                       "start")
            continue
        break
    else:
        raise failure if isinstance(failure, Exception) else GaitVerificationError(failure)
    meta = gait.metadata
    meta["solve_and_polish_seconds"] = time.perf_counter() - t0
    log(f"verified: {meta['verification']['status']}, admissible with margins: "
        f"{meta['verification']['admissible']}")
    return gait


def _exact_gait(model, hybrid, opts, sol, pol, inputs, polish_seconds, collocation_check):
    """The gait on the polished orbit: exact samples (leg by leg after a polish on legs), its
    metadata and its verification."""
    legs = pol["leg_starts"] if pol["legs"] > 3 else None
    phases, durations, theta = exact_samples(hybrid, pol["starts"], inputs, sol.durations[1],
                                             legs=legs, durations=sol.durations)
    gait_inputs = {i: {"t": sol.phases[i]["t"] - sol.phases[i]["t"][0], "u": sol.phases[i]["u"]}
                   for i in (1, 2, 3)}
    x_start = pol["starts"][1]
    step_length = float(model.point("sw_h", phases[3]["q"][-1])[1])
    meta = {"format": FORMAT, "model_hash": model.hash, "speed_mps": opts.speed,
            "achieved_speed_mps": step_length / float(durations.sum()),
            "step_length_m": step_length, "durations_s": durations.tolist(),
            "heel_lift_theta": theta,
            "solver": {k: v for k, v in sol.stats.items()},
            "collocation_durations_s": sol.durations.tolist(),
            "polish": {"residual": pol["residual"], "iterations": pol["iterations"],
                       "jacobians": pol["jacobians"],
                       "history": pol["history"], "seconds": polish_seconds,
                       "legs": pol["legs"],
                       "leg_starts": None if legs is None else {
                           str(i): [[float(t), *map(float, x)] for t, x in legs[i]]
                           for i in (1, 2, 3)}},
            "collocation_resimulation": {
                "phase_end_errors": collocation_check["phase_end_errors"],
                "periodicity_error": collocation_check["periodicity_error"]},
            "options": jsonable(dataclasses.asdict(opts))}
    gait = Gait(phases, gait_inputs, x_start, meta)
    meta["verification"] = verify_exact(model, gait, limits=opts.limits(model))
    return gait


def verify_exact(model, gait: Gait, rtol: float = 1e-11, limits=None) -> dict:
    """Re-simulate one step of a gait with the hybrid simulator's own guards and resets.

    From the gait's start under its inputs; the relabeled end of the step is compared with the
    start, and admissibility is checked on forces recomputed by the dynamics, against the
    design margins (the run carries on past a margin it lacks, to report them all).

    Parameters
    ----------
    model : BipedModel
        The biped.
    gait : Gait
        The gait (its heel-lift threshold sets the guard S_{2->3}).
    rtol : float
        Relative and absolute tolerance of the integration.
    limits : walkbmi.hybrid.admissibility.Limits, optional
        The margins to check; by default those of the gait's own options
        (:meth:`GaitOptions.limits`).

    Returns
    -------
    dict
        ``status`` and ``reason`` of the simulation, ``violations`` (of the margins),
        ``admissible`` (every margin kept), ``physically_admissible`` (the ground's own limits
        kept), ``impacts`` (per impact ``normal_impulse_Ns``, ``impulse_cop_margin_m``,
        ``impulse_friction_ratio``, landing velocities, separation velocities: see
        :meth:`walkbmi.hybrid.ImpulsiveWrench.summary`), ``min_normal_force_N``,
        ``max_friction_ratio``, ``min_cop_margin_m``, ``min_swing_clearance_m``,
        ``periodicity_error`` (inf unless the step completed); for a completed step also
        ``periodicity_error_per_coordinate``, ``durations_s``, ``impact_residuals`` and
        ``impact_energy_loss_J``.

    Examples
    --------
    >>> from walkbmi.gait import verify_exact
    >>> report = verify_exact(model, gait)
    >>> report["status"], bool(report["periodicity_error"] < 1e-4)
    ('completed', True)
    >>> np.round(report["durations_s"], 3)
    array([0.129, 0.271, 0.1  ])
    """
    if limits is None:
        limits = gait_options(gait).limits(model)
    if gait.leg_starts() is not None:
        return verify_legs(model, gait, limits, rtol)
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta, limits=limits)
    traj = hybrid.simulate(gait.x_start, gait.open_loop_controller(), n_steps=1, rtol=rtol,
                           atol=rtol, samples_per_phase=SAMPLES_PER_PHASE, bilateral=True)
    physical = Limits.physical(hybrid.mu)
    impacts, physical_violations = {}, []
    for ev in traj.events:
        if ev.impulse is None:
            continue
        res = hybrid.impacts[ev.source](ev.x_minus)[1]
        impacts[ev.kind], lost = _impact_report(model, hybrid, ev.source, ev.x_minus, res, ev.t,
                                                physical)
        physical_violations += lost
    for seg in traj.segments:
        physical_violations += check_segment(model, seg.phase, seg.step, seg.t, seg.x, seg.lam,
                                             physical)[0]
    out = _report("one step", traj.status, traj.reason, traj.violations, physical_violations,
                  limits, impacts, traj.extremes)
    if traj.status == "completed":
        events = [e for e in traj.events if e.impulse is not None]
        out.update(_periodicity(np.abs(traj.events[-1].x_plus - gait.x_start),
                                [float(s.t[-1] - s.t[0]) for s in traj.segments],
                                [float(e.residual) for e in events],
                                [float(e.kinetic_energy_loss) for e in events]))
    else:
        out["periodicity_error"] = float("inf")
    return out


def _impact_report(model, hybrid, i, x_minus, res, t, physical):
    """An impact's impulsive-wrench summary and its violations of the ground's own limits."""
    w = impulsive_wrench(model, hybrid.impacts[i], x_minus, res, t, 0)
    return w.summary(), w.violations(physical)


def _report(method, status, reason, violations, physical_violations, limits, impacts,
            extremes) -> dict:
    """The verification's admissibility figures (the keys of :func:`verify_exact`)."""
    completed = status == "completed"
    phases: dict = {}  # quantity -> the phases whose forces or clearances broke it
    for v in violations:
        if isinstance(v, Violation) and v.quantity in SEGMENT_QUANTITIES:
            phases.setdefault(v.quantity, set()).add(int(v.phase))
    return {"method": method, "status": status, "reason": reason,
            "violations": [str(v) for v in violations],
            "violation_phases": {k: sorted(ph) for k, ph in sorted(phases.items())},
            "admissible": completed and not violations,
            "physically_admissible": completed and not physical_violations,
            "limits": dataclasses.asdict(limits), "impacts": impacts,
            "min_normal_force_N": extremes.get("min_normal_force_N"),
            "max_friction_ratio": extremes.get("friction_ratio"),
            "min_cop_margin_m": extremes.get("cop_margin_m"),
            "min_swing_clearance_m": extremes.get("swing_clearance_m")}


def _periodicity(err, durations, residuals, losses) -> dict:
    """A completed step's periodicity error (per coordinate), durations and impacts' figures."""
    return {"periodicity_error": float(err.max()),
            "periodicity_error_per_coordinate": err.tolist(), "durations_s": durations,
            "impact_residuals": residuals, "impact_energy_loss_J": losses}


def verify_legs(model, gait: Gait, limits, rtol: float = 1e-11) -> dict:
    """:func:`verify_exact` leg by leg, for a gait polished on shorter shooting legs.

    Each leg is integrated again from its polished start under the gait's inputs
    (:func:`walkbmi.gait.polish.leg_flows`); the legs' joints, the impacts (the hybrid model's
    own resets, :meth:`HybridModel.transition`) and the relabeling must join up. Admissibility is
    checked on the samples of every leg (forces from the dynamics) and on both impacts, with the
    design margins and with the ground's own limits; a guard crossed inside a phase (where a
    single integration would have switched) is a violation.

    Parameters
    ----------
    model : BipedModel
    gait : Gait
        A gait whose metadata has ``polish.leg_starts``.
    limits : walkbmi.hybrid.admissibility.Limits
        The margins to check.
    rtol : float
        Integration tolerance.

    Returns
    -------
    dict
        The keys of :func:`verify_exact` (``method`` ``"legs"``, ``legs``).

    Examples
    --------
    >>> from walkbmi.gait.generate import verify_legs
    >>> verify_legs(model, gait, None)  # the packaged gait has one leg per phase
    Traceback (most recent call last):
    ...
    ValueError: the gait was polished on whole phases: verify it with verify_exact
    """
    from walkbmi.hybrid.admissibility import merge_extremes

    legs = gait.leg_starts()
    if legs is None:
        raise ValueError("the gait was polished on whole phases: verify it with verify_exact")
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta, limits=limits)
    physical = Limits.physical(hybrid.mu)
    inputs = gait.input_functions()
    violations, physical_violations, extremes, impacts = [], [], {}, {}
    jumps, durations, residuals, losses, t_step = [], [], [], [], 0.0
    for i in (1, 2, 3):
        pieces = leg_flows(hybrid, i, legs[i], inputs[i], gait.durations[1], rtol=rtol,
                           duration=gait.durations[i - 1])
        for (_, _, _, xe), (_, x_next) in zip(pieces[:-1], legs[i][1:]):
            jumps.append(np.abs(xe - x_next))
        t = np.concatenate([t0 + sol.t for t0, _, sol, _ in pieces])
        x = np.vstack([sol.y.T for _, _, sol, _ in pieces])
        u = np.array([inputs[i](tt) for tt in t])
        lam = np.array([hybrid.domains[i].dynamics(xx[:N_Q], xx[N_Q:], uu)[1]
                        for xx, uu in zip(x, u)])
        v, ext = check_segment(model, i, 0, t_step + t, x, lam, limits)
        violations += v
        merge_extremes(extremes, ext)
        physical_violations += check_segment(model, i, 0, t_step + t, x, lam, physical)[0]
        guard = hybrid.guards[i]
        early = [tt for tt, xx in zip(t[:-1], x[:-1]) if guard.direction * guard.value(xx) > 0]
        if early:
            violations.append(f"step 0 phase {i} t={t_step + early[0]:.4f} s: {guard.name} "
                              "guard crossed inside the phase")
        x_end, T = pieces[-1][3], pieces[-1][1]
        durations.append(T)
        t_step += T
        x_next = legs[i % 3 + 1][0][1]
        ev, res = hybrid.transition(i, 0, t_step, x_end)
        jumps.append(np.abs(ev.x_plus - x_next))
        if ev.impulse is not None:
            violations += hybrid.impact_violations(i, 0, ev, res)
            impacts[ev.kind], lost = _impact_report(model, hybrid, i, x_end, res, t_step,
                                                    physical)
            physical_violations += lost
            residuals.append(float(ev.residual))
            losses.append(float(ev.kinetic_energy_loss))
    out = _report("legs", "completed", "", violations, physical_violations, limits, impacts,
                  extremes)
    out["legs"] = sum(len(legs[i]) for i in (1, 2, 3))
    out.update(_periodicity(np.max(jumps, axis=0), durations, residuals, losses))
    return out


def gait_options(gait: Gait) -> GaitOptions:
    """The :class:`GaitOptions` a gait was made with (its metadata), defaults for the rest.

    Parameters
    ----------
    gait : Gait

    Returns
    -------
    GaitOptions

    Examples
    --------
    >>> from walkbmi.gait.generate import gait_options
    >>> gait_options(gait).speed
    0.8
    """
    saved = gait.metadata.get("options", {})
    known = {f.name for f in dataclasses.fields(GaitOptions)}
    kwargs = {k: (tuple(tuple(x) if isinstance(x, list) else x for x in v)
                  if isinstance(v, list) else v)
              for k, v in saved.items() if k in known}
    return GaitOptions(**kwargs)
