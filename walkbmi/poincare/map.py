"""The closed-loop Poincare map P(x, xi, w) on S_{1->2} (equation (14)), flat or disturbed.

Starting on S_{1->2} just before toe strike: the impact Delta_{1->2}, the flat-foot flow to the
heel-lift guard, the toe-roll flow to the swing-heel strike, Delta_{3->1} (impact + relabel), and
the heel-roll flow back to toe strike: P = P_1 o P_3 o P_2.

**The ground-height input** ``w`` (m) is the height of the tile the swing heel strikes, above
the current stance tile (:meth:`walkbmi.hybrid.disturbance.Disturbance.heel_strike_height` of
a one-tile terrain): the swing-heel-strike guard sits at ``w`` instead of 0, and after the
impact the robot is lowered by ``w`` so that the new stance heel is at 0 again (the dynamics are
invariant to a vertical shift). ``w = 0`` is the flat map. Its Jacobian ``B = dP/dw`` is
:meth:`walkbmi.poincare.PoincareJacobian.disturbance_jacobian`.
"""
from __future__ import annotations

import numpy as np

from walkbmi.control.params import check_xi
from walkbmi.hybrid.disturbance import Disturbance
from walkbmi.hybrid.simulator import MissedGuardError, flow_to_guard

PHASE_ORDER = (2, 3, 1)  # flows after the toe strike, in order


def closed_loop_flow(closed_loop, i, x0, xi, rtol=1e-11, dense=False, max_time=2.0,
                     guard_offset=0.0):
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
    guard_offset : float
        The guard is crossed where ``value(x) = guard_offset`` (the ground height of a
        swing-heel strike, m); 0 is the flat ground.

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
                         error=lambda msg: MissedGuardError(f"phase {i}: {msg}"),
                         guard_offset=float(guard_offset))


def poincare_map(closed_loop, x, xi, rtol=1e-11, record=False, w=0.0):
    """P(x, xi, w): next pre-toe-strike state from the pre-toe-strike state ``x``.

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
    w : float
        Ground height (m) of the swing-heel strike above the stance tile (module doc); 0, the
        default, is the flat map.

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

    A heel strike 1 mm higher moves the next section state, by about ``B w``
    (:meth:`walkbmi.poincare.PoincareJacobian.disturbance_jacobian`):

    >>> from walkbmi.poincare.section import COORDS
    >>> x_up = poincare_map(orbit.closed_loop, orbit.x_star, xi0(), w=1e-3)
    >>> dz = (x_up - x_next)[list(COORDS)]
    >>> B = pj.disturbance_jacobian(xi0())
    >>> bool(np.linalg.norm(dz - 1e-3 * B[:, 0]) < 0.05 * np.linalg.norm(dz))
    True
    """
    from walkbmi.poincare.section import check_on_section

    xi = check_xi(xi)
    check_on_section(closed_loop.model, x)
    w = float(w)
    ground = Disturbance(tile_heights=(w,))  # one tile: the step's heel strike at w
    hybrid = closed_loop.hybrid
    rec = {"x_minus": {}, "x_plus": {}, "duration": {}, "sol": {}}
    xk, _ = hybrid.reset(1, np.asarray(x, dtype=float))
    rec["x_plus"][1] = xk
    for i in PHASE_ORDER:
        x0 = xk
        xe, T, sol = closed_loop_flow(closed_loop, i, x0, xi, rtol=rtol, dense=record,
                                      guard_offset=ground.heel_strike_height(0) if i == 3
                                      else 0.0)
        rec["sol"][i], rec["duration"][i] = sol, T
        rec["start"] = rec.get("start", {})
        rec["start"][i] = x0
        rec["x_minus"][i] = xe
        if i == 1:
            xk = xe
        else:
            xk, _ = hybrid.reset(i, xe)
            if i == 3 and w:
                xk = ground.shift_after_heel_strike(0, xk)  # the new stance heel at 0 again
            rec["x_plus"][hybrid.next_phase(i)] = xk
    return (xk, rec) if record else xk
