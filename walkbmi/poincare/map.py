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

    Returns (end state, duration, solve_ivp solution); raises :class:`MissedGuardError`."""
    f = closed_loop.rhs(i)
    return flow_to_guard(lambda _t, x: f(x, xi)[0], x0, closed_loop.hybrid.guards[i],
                         rtol=rtol, dense=dense, max_time=max_time,
                         error=lambda msg: MissedGuardError(f"phase {i}: {msg}"))


def poincare_map(closed_loop, x, xi, rtol=1e-11, record=False):
    """P(x, xi): next pre-toe-strike state from the pre-toe-strike state ``x``.

    Raises :class:`walkbmi.poincare.section.SectionError` if ``x`` is not on S_{1->2} and
    :class:`walkbmi.control.params.XiError` for a malformed ``xi``.

    With ``record=True`` also returns a dict with each phase's start/end states, durations and
    dense solutions (the data the variational equations run along).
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
