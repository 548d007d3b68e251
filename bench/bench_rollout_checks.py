"""Benchmark of the orbit and its two checks on the compiled rollout against DOP853, side by side.

Run with ``python bench/bench_rollout_checks.py`` (about 4 minutes on 2 cores, warm compile
cache). On the packaged default orbit (outputs' time constant 0.2 s) and on the orbit of the
packaged human-like 0.7 m/s gait at the library's 0.05 s (built here as the orbit stage builds
it):

* the invariance check (:func:`walkbmi.poincare.orbit.invariance_error`): one closed-loop step
  from x* under three random xi near xi0, by the adaptive DOP853 of
  :func:`walkbmi.poincare.poincare_map` at rtol 1e-12 (before) and by the compiled 8th-order
  rollout at the step :data:`walkbmi.poincare.orbit.INVARIANCE_STEP`
  (:func:`walkbmi.poincare.orbit.rollout_step`, now). The reference is DOP853 at rtol 1e-13.
  It reports the seconds of each (the first rollout of a closed loop includes building its
  steppers), their ratio (now / before), each one's distance to the reference and the
  fixed-point error ``|P(x*, xi) - x*|`` each reads;
* the poincare stage's finite-difference check of A(xi0) (:func:`walkbmi.poincare.fd_check`,
  four random directions, Richardson-extrapolated central differences at h = 1e-3) with
  DOP853's map at rtol 1e-12 (before) and the rollout's (now): the seconds, their ratio and
  the relative error each reads;
* the orbit itself (:func:`walkbmi.poincare.build_orbit`, both rounds of Newton): its fixed
  points on DOP853's map at rtol 1e-11 (before) and on the rollout's (now,
  :func:`walkbmi.poincare.fixed_point`), twice each, alternating: the faster seconds of each,
  their ratio, the maps evaluated and how far each x* is from periodic by DOP853 at 1e-13.

The last line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import json
import platform
import time

import numpy as np


def gaits():
    """Name -> (gait, outputs' time constant): the packaged default gait and the packaged
    human-like 0.7 m/s one at the library's 0.05 s."""
    from walkbmi.gait import load_gait
    from walkbmi.gait.gaitfile import default_gait_path
    from walkbmi.library import example_paths
    from walkbmi.library.build import HUMAN_LIKE_EPS

    return {"default_0.8": (load_gait(default_gait_path()), 0.2),
            f"human_like_0.7_eps{HUMAN_LIKE_EPS}": (
                load_gait(example_paths(0.7, human_like=True)["gait"]), HUMAN_LIKE_EPS)}


def fixed_points(gait, eps) -> dict:
    """build_orbit with its Newton on DOP853's map (before) and on the rollout's (now)."""
    import functools

    import walkbmi.poincare.orbit as orbit_module
    from walkbmi.control import GainSettings, xi0
    from walkbmi.hybrid import HybridModel
    from walkbmi.model import BipedModel
    from walkbmi.poincare import poincare_map
    from walkbmi.poincare.variational import PoincareJacobian

    hybrid = HybridModel(BipedModel(), heel_lift_theta=gait.heel_lift_theta)
    committed, out = orbit_module.fixed_point, {}
    for name in ("dop853", "rollout", "dop853", "rollout"):  # twice each: the faster counts
        orbit_module.fixed_point = functools.partial(committed, integrator=name)
        try:
            t = time.perf_counter()
            orbit = orbit_module.build_orbit(
                hybrid, gait, gains=GainSettings.with_eps(eps),
                jacobian=lambda cl, x, xi: PoincareJacobian(cl, x).jacobian(xi))
            seconds = time.perf_counter() - t
        finally:
            orbit_module.fixed_point = committed
        if name in out:
            out[name]["seconds"] = min(out[name]["seconds"], seconds)
            continue
        periodic = poincare_map(orbit.closed_loop, orbit.x_star, xi0(), rtol=1e-13)
        out[name] = {"seconds": seconds,
                     "maps": sum(len(orbit.info[f"newton_history_{r}"]) for r in (1, 2)),
                     "periodic_to": float(np.abs(periodic - orbit.x_star).max())}
    out["ratio"] = out["rollout"]["seconds"] / out["dop853"]["seconds"]
    return out


def orbits():
    """Name -> orbit: the packaged default one and the human-like 0.7 m/s one at 0.05 s."""
    from walkbmi.gait import load_gait
    from walkbmi.hybrid import HybridModel
    from walkbmi.library import example_paths
    from walkbmi.library.build import HUMAN_LIKE_EPS
    from walkbmi.model import BipedModel
    from walkbmi.control import GainSettings
    from walkbmi.poincare.orbit import build_orbit, default_orbit_path, load_orbit
    from walkbmi.poincare.variational import PoincareJacobian

    model = BipedModel()
    out = {"default_0.8": load_orbit(default_orbit_path(), HybridModel(model))}
    gait = load_gait(example_paths(0.7, human_like=True)["gait"])
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
    out[f"human_like_0.7_eps{HUMAN_LIKE_EPS}"] = build_orbit(
        hybrid, gait, gains=GainSettings.with_eps(HUMAN_LIKE_EPS),
        jacobian=lambda cl, x, xi: PoincareJacobian(cl, x).jacobian(xi))
    return out


def case(orbit, seeds=(0, 1, 2)) -> list:
    """Per random xi: both integrators' section state after one step from x*, timed."""
    from walkbmi.control import xi0
    from walkbmi.poincare import poincare_map
    from walkbmi.poincare.orbit import rollout_step

    cl, rows = orbit.closed_loop, []
    for seed in seeds:
        xi = xi0() + 0.1 * np.random.default_rng(seed).normal(size=xi0().size)
        reference = poincare_map(cl, orbit.x_star, xi, rtol=1e-13)
        t = time.perf_counter()
        before = poincare_map(cl, orbit.x_star, xi, rtol=1e-12)
        before_s = time.perf_counter() - t
        t = time.perf_counter()
        now, _ = rollout_step(cl, orbit.x_star, xi)
        now_s = time.perf_counter() - t
        rows.append({"seed": seed, "before_seconds": before_s, "now_seconds": now_s,
                     "ratio": now_s / before_s,
                     "before_to_reference": float(np.abs(before - reference).max()),
                     "now_to_reference": float(np.abs(now - reference).max()),
                     "before_fixed_point_error": float(np.abs(before - orbit.x_star).max()),
                     "now_fixed_point_error": float(np.abs(now - orbit.x_star).max())})
    return rows


def fd_checks(orbit) -> dict:
    """fd_check of A(xi0) with DOP853's map (before) and the rollout's (now)."""
    import walkbmi.poincare.orbit as orbit_module
    from walkbmi.control import xi0
    from walkbmi.poincare import PoincareJacobian

    A = PoincareJacobian.from_orbit(orbit).jacobian(xi0())
    cl, out = orbit.closed_loop, {}
    committed = orbit_module.rollout_step

    def falls(*args, **kw):  # makes fd_check take its DOP853 fallback: the check before
        raise orbit_module.OrbitError("the benchmark's DOP853 run")

    for name, step in (("dop853", falls), ("rollout", committed)):
        orbit_module.rollout_step = step
        try:
            check = orbit_module.fd_check(cl, orbit.x_star, xi0(), A, directions=4)
        finally:
            orbit_module.rollout_step = committed
        out[name] = {"seconds": check["seconds"], "relative_error": check["relative_error"],
                     "integrator": check["integrator"]}
    out["ratio"] = out["rollout"]["seconds"] / out["dop853"]["seconds"]
    return out


def main() -> dict:
    result = {"machine": platform.processor() or platform.machine()}
    for name, (gait, eps) in gaits().items():
        fp = result.setdefault(name, {})["fixed_point"] = fixed_points(gait, eps)
        print(f"{name} orbit: Newton on DOP853 {fp['dop853']['seconds']:.2f} s "
              f"({fp['dop853']['maps']} maps, periodic to {fp['dop853']['periodic_to']:.1e} by "
              f"DOP853 1e-13), on the rollout {fp['rollout']['seconds']:.2f} s "
              f"({fp['rollout']['maps']}, {fp['rollout']['periodic_to']:.1e}), ratio "
              f"{fp['ratio']:.2f}")
    for name, orbit in orbits().items():
        rows = result[name]["invariance"] = case(orbit)
        for r in rows:
            print(f"{name} xi seed {r['seed']}: DOP853 1e-12 {r['before_seconds']:.2f} s "
                  f"({r['before_to_reference']:.1e} from 1e-13), rollout "
                  f"{r['now_seconds']:.2f} s ({r['now_to_reference']:.1e}), ratio "
                  f"{r['ratio']:.2f}; |P(x*, xi) - x*| {r['before_fixed_point_error']:.1e} and "
                  f"{r['now_fixed_point_error']:.1e}")
        fd = result[name]["fd_check"] = fd_checks(orbit)
        print(f"{name} fd_check of A(xi0), 4 directions: DOP853 {fd['dop853']['seconds']:.2f} s "
              f"(relative error {fd['dop853']['relative_error']:.1e}), rollout "
              f"{fd['rollout']['seconds']:.2f} s ({fd['rollout']['relative_error']:.1e}; "
              f"{fd['rollout']['integrator']}), ratio {fd['ratio']:.2f}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
