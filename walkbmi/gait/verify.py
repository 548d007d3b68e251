"""Independent verification of a gait: re-simulate it with the hybrid model's own dynamics.

Each phase is integrated (DOP853, rtol 1e-10) from the gait's state at the start of the phase
under the gait's inputs, interpolated as the collocation assumes (quadratic in time through each
interval's node, midpoint and node: Hermite-Simpson). The phase's end state is compared with the
gait's, the reset maps are applied to the re-simulated end states, and the state after the
swing-heel strike and relabeling is compared with the start of the step. Contact forces are
recomputed from the dynamics (equation (4)) along the re-simulation and every admissibility
limit is checked.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import check_segment, merge_extremes


def input_interpolant(t_points, u_points):
    """``u(t)``: piecewise quadratic through node, midpoint, node of each collocation interval.

    This is the input that Hermite-Simpson collocation assumes between its points.

    Parameters
    ----------
    t_points : array_like, shape (2 N + 1,)
        Equally spaced node, midpoint, node, ... times of ``N`` intervals.
    u_points : array_like, shape (2 N + 1, m)
        Inputs at those times.

    Returns
    -------
    callable
        ``u(t)``, an (m,) array; outside ``[t_points[0], t_points[-1]]`` the end intervals'
        quadratics extrapolate.

    Examples
    --------
    >>> from walkbmi.gait import input_interpolant
    >>> u = input_interpolant([0.0, 0.5, 1.0], [[0.0], [1.0], [4.0]])  # u = 4 t^2
    >>> u(0.25), u(0.75)
    (array([0.25]), array([2.25]))
    """
    t_points = np.asarray(t_points)
    u_points = np.asarray(u_points)
    n_int = (len(t_points) - 1) // 2
    t0, t1 = t_points[0], t_points[-1]
    h = (t1 - t0) / n_int

    def u(t):
        k = int(np.clip((t - t0) // h, 0, n_int - 1))
        s = (t - (t0 + k * h)) / h
        a, m, b = u_points[2 * k], u_points[2 * k + 1], u_points[2 * k + 2]
        # Lagrange basis on s = 0, 1/2, 1
        return a * (2 * s - 1) * (s - 1) + m * 4 * s * (1 - s) + b * s * (2 * s - 1)
    return u


def verify_gait(hybrid, gait, rtol: float = 1e-10) -> dict:
    """Re-simulate each phase of ``gait`` and check periodicity and admissibility.

    Each phase runs for the gait's own duration (no guards): this checks a collocation
    solution as well as an exact orbit. :func:`verify_exact` instead lets the hybrid
    simulator's guards end the phases.

    Parameters
    ----------
    hybrid : HybridModel
        Supplies the domains' dynamics, the resets, the guards and the friction coefficient.
    gait : GaitSolution or Gait
        Anything whose ``phases[i]`` hold ``t``, ``q``, ``qd``, ``u``: ``u(t)`` is interpolated
        quadratically through them (:func:`input_interpolant`), exactly the collocation's
        inputs for a :class:`GaitSolution`, a close approximation for a Gait's dense samples.
    rtol : float
        Relative and absolute tolerance of the DOP853 integration.

    Returns
    -------
    dict
        ``phase_end_errors`` (max abs per phase), ``periodicity_error`` (max abs over the 28
        coordinates of reset(resimulated end of step) - start of step) and
        ``periodicity_error_per_coordinate``, ``reset_1_2_error``, ``guard_values`` at the
        re-simulated ends of phases 1 and 3, ``min_normal_force_N``, ``max_friction_ratio``,
        ``min_cop_margin_m``, ``min_swing_clearance_m``, ``violations``.

    Raises
    ------
    RuntimeError
        If the integration of a phase fails.

    Examples
    --------
    >>> from walkbmi.gait import verify_gait
    >>> report = verify_gait(hybrid, gait)
    >>> bool(report["periodicity_error"] < 1e-4), report["violations"]
    (True, [])
    """
    model = hybrid.model
    ends, errors, violations, extremes = {}, {}, [], {}
    for i in (1, 2, 3):
        ph = gait.phases[i]
        dom = hybrid.domains[i]
        u_of_t = input_interpolant(ph["t"], ph["u"])
        x0 = np.concatenate([ph["q"][0], ph["qd"][0]])

        def rhs(t, x, dom=dom, u_of_t=u_of_t):
            qdd, _ = dom.dynamics(x[:N_Q], x[N_Q:], u_of_t(t))
            return np.concatenate([x[N_Q:], qdd])

        ts = np.linspace(ph["t"][0], ph["t"][-1], 4 * len(ph["t"]))
        sol = solve_ivp(rhs, (ts[0], ts[-1]), x0, method="DOP853", rtol=rtol, atol=rtol,
                        t_eval=ts)
        if not sol.success:
            raise RuntimeError(f"re-simulation of phase {i} failed: {sol.message}")
        xs = sol.y.T
        ends[i] = xs[-1]
        errors[i] = float(np.max(np.abs(xs[-1] - np.concatenate([ph["q"][-1], ph["qd"][-1]]))))
        us = np.array([u_of_t(t) for t in ts])
        lams = np.array([dom.dynamics(x[:N_Q], x[N_Q:], u)[1] for x, u in zip(xs, us)])
        v, ext = check_segment(model, i, 0, ts, xs, lams, hybrid.mu)
        violations += v
        merge_extremes(extremes, ext)
    start = np.concatenate([gait.phases[1]["q"][0], gait.phases[1]["qd"][0]])
    after_step, _ = hybrid.reset(3, ends[3])
    after_12, _ = hybrid.reset(1, ends[1])
    x2 = np.concatenate([gait.phases[2]["q"][0], gait.phases[2]["qd"][0]])
    guards = {i: float(hybrid.guards[i].value(ends[i])) for i in (1, 3)}
    return {"phase_end_errors": errors,
            "periodicity_error": float(np.max(np.abs(after_step - start))),
            "periodicity_error_per_coordinate": np.abs(after_step - start),
            "reset_1_2_error": float(np.max(np.abs(after_12 - x2))),
            "guard_values": guards,
            "min_normal_force_N": extremes.get("min_normal_force_N"),
            "max_friction_ratio": extremes.get("friction_ratio"),
            "min_cop_margin_m": extremes.get("cop_margin_m"),
            "min_swing_clearance_m": extremes.get("swing_clearance_m"),
            "violations": violations}
