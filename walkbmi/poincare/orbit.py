"""The invariant periodic orbit O of the closed-loop hybrid system (Assumptions 1 and 3).

1. Sample the gait's exact open-loop orbit densely on Chebyshev points of every collocation
   interval and fit q_d,i(theta), theta_dot*(theta) and u_A*(theta) (:mod:`desired`).
2. Polish: Newton on the fixed point of the closed-loop Poincare map P(., xi0) in section
   coordinates; the orbit found differs from the gait by the gait's own periodicity error
   (~1e-5) in the unactuated coordinates.
3. Re-sample that closed-loop orbit and re-fit the desired evolution, so that q = q_d(theta)
   holds on it in all 14 coordinates; polish again. Then the orbit is an integral curve of
   f_cl(., xi) for every xi (Assumption 3), which :func:`invariance_error` measures.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from walkbmi.control.desired import DesiredEvolution, fit_desired
from walkbmi.control.params import ANKLE_INPUT, xi0
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.control.virtual import ClosedLoop, GainSettings
from walkbmi.coordinates import N_Q
from walkbmi.io import write_npz
from walkbmi.poincare import section
from walkbmi.poincare.map import poincare_map

SAMPLES_PER_INTERVAL = 24


class OrbitError(RuntimeError):
    """The closed-loop fixed point could not be found."""


@dataclass
class Orbit:
    """The invariant orbit: fixed point ``x_star`` (pre-toe-strike, on S_{1->2}), phase
    durations, the fitted desired evolution, and the closed loop built on it."""

    x_star: np.ndarray
    durations: dict
    desired: DesiredEvolution
    closed_loop: ClosedLoop
    info: dict = field(default_factory=dict)


def _chebyshev_times(t_nodes, n=SAMPLES_PER_INTERVAL):
    out = []
    k = np.arange(n)
    for a, b in zip(t_nodes[:-1], t_nodes[1:]):
        out.append((a + b) / 2 - (b - a) / 2 * np.cos(np.pi * (k + 0.5) / n))
    return np.concatenate(out)


def sample_orbit(sols, t_nodes, inputs) -> tuple[dict, dict]:
    """Samples (theta, q, theta_rate, u) per phase and the theta breakpoints, from dense
    solutions ``sols[i]`` and the interval boundaries ``t_nodes[i]`` (phase time).
    ``inputs[i](t, x)`` gives the input along the orbit."""
    samples, breaks = {}, {}
    for i in (1, 2, 3):
        ts = _chebyshev_times(t_nodes[i])
        X = sols[i].sol(ts).T
        samples[i] = {"theta": X[:, THETA_INDEX], "q": X[:, :N_Q],
                      "theta_rate": X[:, N_Q + THETA_INDEX],
                      "u": np.array([inputs[i](t, x) for t, x in zip(ts, X)])}
        breaks[i] = sols[i].sol(t_nodes[i])[THETA_INDEX]
    return samples, breaks


def desired_from_gait(hybrid, gait) -> tuple[DesiredEvolution, dict]:
    """Fit the desired evolution on the gait's exact open-loop orbit."""
    from walkbmi.gait.polish import phase_flow

    fns = gait.input_functions()
    sols, t_nodes = {}, {}
    for i in (1, 2, 3):
        x0 = np.concatenate([gait.phases[i]["q"][0], gait.phases[i]["qd"][0]])
        T = gait.durations[i - 1]
        _, te, sol = phase_flow(hybrid, i, x0, fns[i], duration=T, dense=True)
        tn = gait.inputs[i]["t"][0::2].copy()
        tn[-1] = te
        sols[i], t_nodes[i] = sol, tn
    samples, breaks = sample_orbit(sols, t_nodes, {i: (lambda t, x, f=fns[i]: f(t))
                                                   for i in (1, 2, 3)})
    return fit_desired(samples, breaks, ANKLE_INPUT), t_nodes


def fd_section_jacobian(cl, x, xi, h=1e-4, rtol=1e-12):
    """Central finite differences of P in section coordinates (21 x 21): the reference the
    variational Jacobian is tested against, and a fallback for Newton."""
    z = section.to_coordinates(x)
    ankle = x[section.ELIMINATED]
    cols = []
    for k in range(section.DIM):
        e = np.zeros(section.DIM)
        e[k] = h
        xp = section.from_coordinates(cl.model, z + e, ankle)
        xm = section.from_coordinates(cl.model, z - e, ankle)
        cols.append((section.to_coordinates(poincare_map(cl, xp, xi, rtol))
                     - section.to_coordinates(poincare_map(cl, xm, xi, rtol))) / (2 * h))
    return np.array(cols).T


def fixed_point(cl, x_guess, xi, jacobian=None, tol=1e-7, target=1e-10, max_iter=6,
                log=None):
    """Newton on P(x, xi) = x in section coordinates.

    Iterates towards ``target`` until the residual stops decreasing (the map is computed to
    about 1e-9 by the integrator at rtol 1e-11) and accepts the best iterate if it is below
    ``tol``."""
    model = cl.model
    x = section.from_coordinates(model, section.to_coordinates(x_guess),
                                 x_guess[section.ELIMINATED])
    history, best = [], None
    for it in range(max_iter + 1):
        r = section.to_coordinates(poincare_map(cl, x, xi)) - section.to_coordinates(x)
        history.append(float(np.max(np.abs(r))))
        if log:
            log(f"fixed point {it}: residual {history[-1]:.2e}")
        if best is not None and history[-1] >= best[0]:
            break
        best = (history[-1], x)
        if history[-1] <= target or it == max_iter:
            break
        A = jacobian(x, xi) if jacobian is not None else fd_section_jacobian(cl, x, xi)
        dz = np.linalg.solve(A - np.eye(section.DIM), -r)
        x = section.from_coordinates(model, section.to_coordinates(x) + dz,
                                     x[section.ELIMINATED])
    if best[0] > tol:
        raise OrbitError(f"closed-loop fixed point residual {best[0]:.2e} after "
                         f"{len(history) - 1} Newton iterations; history {history}")
    return best[1], history


def build_orbit(hybrid, gait, gains: GainSettings = GainSettings(), jacobian=None,
                log=None) -> Orbit:
    """Steps 1-3 of the module docstring."""
    t0 = time.perf_counter()
    desired, t_nodes = desired_from_gait(hybrid, gait)
    x_guess = np.concatenate([gait.phases[1]["q"][-1], gait.phases[1]["qd"][-1]])
    info = {}
    for rnd in (1, 2):
        cl = ClosedLoop(hybrid, desired, gains)
        jac = (lambda x, xi, cl=cl: jacobian(cl, x, xi)) if jacobian else None
        x_star, hist = fixed_point(cl, x_guess, xi0(), jacobian=jac, log=log)
        info[f"newton_history_{rnd}"] = hist
        _, rec = poincare_map(cl, x_star, xi0(), record=True)
        if rnd == 2:
            break
        # re-fit on the closed-loop orbit, cut at the same theta breakpoints
        tn = {}
        for i in (1, 2, 3):
            sol = rec["sol"][i]
            ths = desired.q_d[i].breaks
            tt = np.linspace(0, rec["duration"][i], 4001)
            th = sol.sol(tt)[THETA_INDEX]
            tn[i] = np.interp(ths, th, tt)
            tn[i][0], tn[i][-1] = 0.0, rec["duration"][i]
        ctl = {i: (lambda t, x, i=i, c=cl: c.control(i, x, xi0())) for i in (1, 2, 3)}
        samples, breaks = sample_orbit(rec["sol"], tn, ctl)
        desired = fit_desired(samples, breaks, ANKLE_INPUT)
        x_guess = x_star
    info["seconds"] = time.perf_counter() - t0
    return Orbit(x_star, dict(rec["duration"]), desired, cl, info)


def invariance_error(orbit: Orbit, xi) -> dict:
    """How far the orbit moves when xi changes (Assumption 3).

    Returns ``fixed_point_error`` = max |P(x*, xi) - x*| and ``control_error`` = max over the
    orbit samples of |Gamma_i(x, xi) - Gamma_i(x, xi0)|."""
    cl = orbit.closed_loop
    x_next, rec = poincare_map(cl, orbit.x_star, xi, record=True)
    err_u = 0.0
    for i in (1, 2, 3):
        sol = rec["sol"][i]
        for t in np.linspace(0, rec["duration"][i], 15):
            x = sol.sol(t)
            err_u = max(err_u, float(np.max(np.abs(cl.control(i, x, xi) - cl.control(i, x, xi0())))))
    return {"fixed_point_error": float(np.max(np.abs(x_next - orbit.x_star))),
            "control_error": err_u}


ORBIT_FORMAT = "walkbmi-orbit/1"


def save_orbit(orbit: Orbit, path, model_hash: str, gait_meta: dict) -> None:
    """Write ``orbit.npz``: fixed point, durations, desired evolution, gains, provenance."""
    import json

    meta = {"format": ORBIT_FORMAT, "model_hash": model_hash,
            "gait_durations_s": gait_meta.get("durations_s"),
            "heel_lift_theta": float(gait_meta["heel_lift_theta"]),
            "durations_s": {str(k): v for k, v in orbit.durations.items()},
            "gains": {"eps": orbit.closed_loop.gains.eps, "kp": orbit.closed_loop.gains.kp,
                      "kd": orbit.closed_loop.gains.kd},
            "info": orbit.info}
    write_npz(path, compressed=True, metadata=np.array(json.dumps(meta)), x_star=orbit.x_star,
              **orbit.desired.to_arrays())


def load_orbit(path, hybrid) -> Orbit:
    """Read an orbit file made for ``hybrid.model`` (refuses another model's)."""
    import json

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["metadata"]))
        arr = {k: z[k] for k in z.files}
    if meta.get("format") != ORBIT_FORMAT:
        raise OrbitError(f"{path} is not a walkbmi orbit file")
    if meta["model_hash"] != hybrid.model.hash:
        raise OrbitError(f"{path} was made for model {meta['model_hash']}, the current model is "
                         f"{hybrid.model.hash}; rebuild it with `walkbmi orbit`")
    from walkbmi.hybrid import guards as G

    hybrid.guards[2] = G.heel_lift(hybrid.model, meta["heel_lift_theta"])
    desired = DesiredEvolution.from_arrays(arr)
    cl = ClosedLoop(hybrid, desired, GainSettings(**meta["gains"]))
    durations = {int(k): v for k, v in meta["durations_s"].items()}
    return Orbit(arr["x_star"], durations, desired, cl, meta.get("info", {}))


def default_orbit_path():
    from importlib import resources
    from pathlib import Path

    return Path(str(resources.files("walkbmi.control") / "data" / "orbit_default.npz"))
