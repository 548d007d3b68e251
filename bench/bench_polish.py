"""Benchmark of the gait polish's Jacobian: exact (variational) against finite differences.

Run with ``python bench/bench_polish.py`` (about 4 minutes on 2 cores, warm compile cache). On
the packaged plain 0.8 m/s gait (three shooting legs, whole phases) and the packaged human-like
0.8 m/s gait (its polished shooting legs) it forms the block Jacobian of the polish's
periodicity conditions twice, side by side: by the variational equation along each leg with the
saltation projection and the impact's Jacobian (what :func:`walkbmi.gait.polish.polish_periodic`
does), and by forward finite differences of the legs (what it did before: 29 integrations of
every leg at rtol 1e-11, step 1e-7). It reports the seconds, their ratio (finite differences /
exact) and the largest difference relative to the largest entry.

Then the whole polish, by the chord method (the Jacobian kept while the residual falls tenfold a
step, the default) and by Newton's (a Jacobian every step), side by side from the same starts:
each gait's polished leg starts with a random error of 1e-5 (three seeds). It reports the seconds,
their ratio (chord / Newton), the Jacobians formed, the final residuals and the largest
difference of the polished starts. The last line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import json
import platform
import sys
import time

import numpy as np


def fd_leg_jacobian(leg, x, step=1e-7):
    """Forward differences of one leg's map (the polish's former Jacobian)."""
    fx = leg(x)
    J = np.empty((x.size, x.size))
    for j in range(x.size):
        h = step * max(1.0, abs(x[j]))
        xp = x.copy()
        xp[j] += h
        J[:, j] = (leg(xp) - fx) / h
    return J


def leg_cuts(gait):
    """Phase -> the polished ``(phase time, state)`` at each leg's start (one leg a phase for a
    gait polished on whole phases)."""
    legs = gait.leg_starts()
    if legs is not None:
        return legs
    return {i: [(0.0, np.concatenate([gait.phases[i]["q"][0], gait.phases[i]["qd"][0]]))]
            for i in (1, 2, 3)}


def polish_case(name, gait, model, seeds=(1, 2, 3)):
    """The chord polish against Newton's from the same perturbed leg starts."""
    from walkbmi.gait.polish import polish_periodic
    from walkbmi.hybrid import HybridModel

    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
    cuts = leg_cuts(gait)
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        start = {i: [(t, x + 1e-5 * rng.standard_normal(x.size)) for t, x in cuts[i]]
                 for i in (1, 2, 3)}
        out = {}
        for chord in (True, False):
            t = time.perf_counter()
            pol = polish_periodic(hybrid, {i: c[0][1] for i, c in start.items()},
                                  gait.input_functions(), gait.durations[1],
                                  durations=gait.durations, cuts=start, chord=chord)
            out[chord] = (time.perf_counter() - t, pol)
        diff = max(float(np.abs(a - b).max()) for i in (1, 2, 3)
                   for (_, a), (_, b) in zip(out[True][1]["leg_starts"][i],
                                             out[False][1]["leg_starts"][i]))
        rows.append({"case": name, "seed": seed, "legs": out[True][1]["legs"],
                     "chord_seconds": out[True][0], "newton_seconds": out[False][0],
                     "chord_over_newton": out[True][0] / out[False][0],
                     "chord_jacobians": out[True][1]["jacobians"],
                     "newton_jacobians": out[False][1]["jacobians"],
                     "chord_residual": out[True][1]["residual"],
                     "newton_residual": out[False][1]["residual"], "start_difference": diff})
    return rows


def case(name, gait, model):
    from walkbmi.gait.polish import _legs
    from walkbmi.hybrid import HybridModel

    cuts = leg_cuts(gait)
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
    legs = _legs(hybrid, gait.input_functions(), {i: [t for t, _ in cuts[i]] for i in (1, 2, 3)},
                 gait.durations[1], gait.durations)
    starts = [x for i in (1, 2, 3) for _, x in cuts[i]]
    legs[0].jacobian(starts[0])  # compiles (or loads) the linearization first
    t = time.perf_counter()
    exact = [leg.jacobian(x) for leg, x in zip(legs, starts)]
    exact_s = time.perf_counter() - t
    t = time.perf_counter()
    fd = [fd_leg_jacobian(leg, x) for leg, x in zip(legs, starts)]
    fd_s = time.perf_counter() - t
    diff = max(float(np.abs(a - b).max() / np.abs(a).max()) for a, b in zip(exact, fd))
    return {"case": name, "legs": len(legs), "exact_seconds": exact_s, "fd_seconds": fd_s,
            "fd_over_exact": fd_s / exact_s, "max_relative_difference": diff}


def main() -> list:
    from walkbmi.gait import default_gait_path, load_gait
    from walkbmi.library import example_paths
    from walkbmi.model import BipedModel

    model = BipedModel()
    gaits = {"plain 0.8 m/s (whole phases)": load_gait(default_gait_path(), model),
             "human-like 0.8 m/s (legs)": load_gait(example_paths(0.8, human_like=True)["gait"],
                                                     model)}
    results = [case(name, gait, model) for name, gait in gaits.items()]
    for r in results:
        print(f"{r['case']:32s} {r['legs']:3d} legs  exact {r['exact_seconds']:6.2f} s  "
              f"finite differences {r['fd_seconds']:6.2f} s  ratio {r['fd_over_exact']:5.1f}  "
              f"difference {r['max_relative_difference']:.1e}", file=sys.stderr)
    polish = [row for name, gait in gaits.items() for row in polish_case(name, gait, model)]
    for r in polish:
        print(f"{r['case']:32s} seed {r['seed']}  chord {r['chord_seconds']:5.2f} s "
              f"({r['chord_jacobians']} Jacobians, residual {r['chord_residual']:.1e})  Newton "
              f"{r['newton_seconds']:5.2f} s ({r['newton_jacobians']}, "
              f"{r['newton_residual']:.1e})  ratio {r['chord_over_newton']:.2f}  starts "
              f"{r['start_difference']:.1e}", file=sys.stderr)
    print(json.dumps({"machine": platform.processor() or platform.machine(), "cases": results,
                      "polish": polish}))
    return results + polish


if __name__ == "__main__":
    main()
