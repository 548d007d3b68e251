"""Benchmark of the closed-loop orbit's fixed point: the chord Newton against Newton's method.

Run with ``python bench/bench_orbit.py`` (about 3 minutes on 2 cores, warm compile cache). On the
packaged plain 0.8 m/s gait (``walkbmi design``'s orbit stage, outputs' time constant 0.2 s) and
the packaged human-like 0.7 m/s gait (the library's, 0.05 s; the 0.6 m/s one before e2a73ee) it
builds the invariant orbit (:func:`walkbmi.poincare.orbit.build_orbit`, two rounds of Newton on the
closed-loop Poincare map with the exact Jacobian, as the orbit stage does) twice, side by side: with
the Jacobian formed at every Newton step (Newton's method, before) and kept while the residual is
below tolerance or falls tenfold a step (the chord method, now,
:func:`walkbmi.poincare.orbit.fixed_point`). It reports the seconds, their ratio (now / before), the
Jacobians formed, the map's evaluations, the fixed point's residual, its invariance error at one
random xi near xi0 (:func:`walkbmi.poincare.orbit.invariance_error`) and how far apart the two x*
are. Below the tolerance both walk on the integrator's noise (1e-8), so the two runs end at
different points of it. The last line of stdout is one JSON object with every number."""
from __future__ import annotations

import functools
import json
import platform
import time

import numpy as np


def build(gait, model, eps, chord: bool) -> dict:
    """One orbit, with the fixed point's chord method on or off."""
    import walkbmi.poincare.orbit as orbit_module
    from walkbmi.control import GainSettings, xi0
    from walkbmi.hybrid import HybridModel
    from walkbmi.poincare.variational import PoincareJacobian

    formed = []

    def jacobian(cl, x, xi):  # the orbit stage's exact A, counted
        formed.append(1)
        return PoincareJacobian(cl, x).jacobian(xi)

    original = orbit_module.fixed_point
    orbit_module.fixed_point = functools.partial(original, chord=chord)
    try:
        hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
        t = time.perf_counter()
        orbit = orbit_module.build_orbit(hybrid, gait, gains=GainSettings.with_eps(eps),
                                         jacobian=jacobian)
        seconds = time.perf_counter() - t
    finally:
        orbit_module.fixed_point = original
    xi = xi0() + 0.1 * np.random.default_rng(0).normal(size=xi0().size)
    return {"seconds": seconds, "jacobians": len(formed),
            "evaluations": len(orbit.info["newton_history_1"])
            + len(orbit.info["newton_history_2"]),
            "residual": min(orbit.info["newton_history_2"]),
            "invariance_error": orbit_module.invariance_error(orbit, xi)["fixed_point_error"],
            "x_star": orbit.x_star}


def main() -> list:
    from walkbmi.gait import default_gait_path, load_gait
    from walkbmi.library import HUMAN_LIKE_EPS, example_paths
    from walkbmi.model import BipedModel

    model = BipedModel()
    cases = [("plain 0.8 m/s", load_gait(default_gait_path(), model), 0.2),
             ("human-like 0.7 m/s", load_gait(example_paths(0.7, human_like=True)["gait"],
                                               model), HUMAN_LIKE_EPS)]
    build(cases[0][1], model, cases[0][2], True)  # compiles (or loads) the closed loop first
    rows = []
    for name, gait, eps in cases:
        before, now = (build(gait, model, eps, chord) for chord in (False, True))
        diff = float(np.abs(before.pop("x_star") - now.pop("x_star")).max())
        row = {"case": name, "eps_s": eps, "before": before, "now": now,
               "ratio": now["seconds"] / before["seconds"], "x_star_difference": diff}
        rows.append(row)
        print(f"{name:20s} Newton {before['seconds']:5.1f} s ({before['jacobians']} Jacobians, "
              f"{before['evaluations']} maps, residual {before['residual']:.1e}, invariance "
              f"{before['invariance_error']:.1e})  chord {now['seconds']:5.1f} s "
              f"({now['jacobians']}, {now['evaluations']}, {now['residual']:.1e}, "
              f"{now['invariance_error']:.1e})  ratio {row['ratio']:.2f}  x* {diff:.1e}",
              flush=True)
    print(json.dumps({"machine": platform.processor() or platform.machine(), "cases": rows}))
    return rows


if __name__ == "__main__":
    main()
