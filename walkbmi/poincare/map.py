"""The closed-loop Poincare map P(x, xi) on S_{1->2} (equation (14)).

Starting on S_{1->2} just before toe strike: the impact Delta_{1->2}, the flat-foot flow to the
heel-lift guard, the toe-roll flow to the swing-heel strike, Delta_{3->1} (impact + relabel), and
the heel-roll flow back to toe strike: P = P_1 o P_3 o P_2.
"""
from __future__ import annotations

import numpy as np

from walkbmi.control.params import check_xi
from walkbmi.hybrid.simulator import MissedGuardError, flow_to_guard

PHASE_ORDER = (2, 3, 1)  # flows after the toe strike, in order


def closed_loop_flow(closed_loop, i, x0, xi, rtol=1e-11, dense=False, max_time=2.0):
    """Integrate phase ``i`` under Gamma_i(., xi) until its guard.

    Parameters
    ----------
    closed_loop : walkbmi.control.virtual.ClosedLoop
    i : int
        Phase.
    x0 : array_like (28,)
        A state of phase ``i``.
    xi : array_like (275,)
        Controller parameters.
    rtol : float
        DOP853 tolerance (relative and absolute).
    dense : bool
        Keep the dense output of the solution.
    max_time : float
        The guard must be crossed within this time (s).

    Returns
    -------
    x_end : numpy.ndarray (28,)
        The state on the guard.
    duration : float
    sol : scipy.integrate.OdeResult

    Raises
    ------
    walkbmi.hybrid.simulator.MissedGuardError
        If the guard is not reached within ``max_time``.

    Examples
    --------
    The flat-foot phase of the orbit, from just after its toe strike:

    >>> from walkbmi.control.params import xi0
    >>> from walkbmi.poincare import closed_loop_flow
    >>> cl = orbit.closed_loop
    >>> x2 = cl.hybrid.reset(1, orbit.x_star)[0]
    >>> x_end, T, _ = closed_loop_flow(cl, 2, x2, xi0())
    >>> round(T, 4), round(orbit.durations[2], 4)
    (0.2711, 0.2711)
    """
    f = closed_loop.rhs(i)
    return flow_to_guard(lambda _t, x: f(x, xi)[0], x0, closed_loop.hybrid.guards[i],
                         rtol=rtol, dense=dense, max_time=max_time,
                         error=lambda msg: MissedGuardError(f"phase {i}: {msg}"))


def poincare_map(closed_loop, x, xi, rtol=1e-11, record=False):
    """P(x, xi): next pre-toe-strike state from the pre-toe-strike state ``x``.

    Parameters
    ----------
    closed_loop : walkbmi.control.virtual.ClosedLoop
    x : array_like (28,)
        A state on S_{1->2} (heel-roll, just before toe strike).
    xi : array_like (275,)
        Controller parameters.
    rtol : float
        DOP853 tolerance of each phase's flow.
    record : bool
        Also return what the variational equations run along.

    Returns
    -------
    x_next : numpy.ndarray (28,)
        ``P(x, xi)``, again on S_{1->2}.
    record : dict
        Only with ``record=True``: per phase ``i`` its ``start`` and end (``x_minus``) states,
        ``duration`` and dense solve_ivp solution ``sol``; ``x_plus``, post-reset states keyed
        by the phase they start (1 and 3; the post-toe-strike state is ``start[2]``).

    Raises
    ------
    walkbmi.poincare.section.SectionError
        If ``x`` is not on S_{1->2}.
    walkbmi.control.params.XiError
        For a malformed ``xi``.
    walkbmi.hybrid.simulator.MissedGuardError
        If a phase does not reach its guard.

    Examples
    --------
    The orbit's fixed point (to the tolerance it was solved to):

    >>> from walkbmi.control.params import xi0
    >>> from walkbmi.poincare import poincare_map
    >>> x_next = poincare_map(orbit.closed_loop, orbit.x_star, xi0())
    >>> bool(np.max(np.abs(x_next - orbit.x_star)) < 1e-7)
    True
    """
    from walkbmi.poincare.section import check_on_section

    xi = check_xi(xi)
    check_on_section(closed_loop.model, x)
    hybrid = closed_loop.hybrid
    rec = {"x_minus": {}, "x_plus": {}, "duration": {}, "sol": {}}
    xk, _ = hybrid.reset(1, np.asarray(x, dtype=float))
    rec["x_plus"][1] = xk
    for i in PHASE_ORDER:
        x0 = xk
        xe, T, sol = closed_loop_flow(closed_loop, i, x0, xi, rtol=rtol, dense=record)
        rec["sol"][i], rec["duration"][i] = sol, T
        rec["start"] = rec.get("start", {})
        rec["start"][i] = x0
        rec["x_minus"][i] = xe
        if i == 1:
            xk = xe
        else:
            xk, _ = hybrid.reset(i, xe)
            rec["x_plus"][hybrid.next_phase(i)] = xk
    return (xk, rec) if record else xk
