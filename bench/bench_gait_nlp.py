"""Benchmark of the gait NLP's two speed levers, each side by side with what it replaced.

Run with ``python bench/bench_gait_nlp.py`` (about 6 minutes on 2 cores). On the human-like
library's warm-started solves (each speed from a neighbour's packaged gait, as the library's
continuation makes them; 0.6 m/s from 0.7 m/s, 0.7 m/s from 0.6 m/s before e2a73ee packaged
0.7 instead of 0.6):

* **ordering**: IPOPT with MUMPS's automatic ordering (``mumps_pivot_order`` 7, before) and with
  the approximate minimum fill ordering (2, :data:`walkbmi.gait.nlp.IPOPT_LINEAR_SOLVER`):
  seconds, iterations and seconds per iteration net of the solver's construction, and whether
  both found the same gait (phase durations);
* **re-solve**: a solve with more margin (what :func:`walkbmi.gait.make_gait` does when the
  polish lost some) on a freshly built NLP (before) and on the built one
  (:class:`walkbmi.gait.GaitNLP`, now), and the largest difference of their solutions.

Ratios are now / before (below 1: faster). The last line of stdout is one JSON object with
every number.
"""
from __future__ import annotations

import dataclasses
import json
import platform
import time

import numpy as np

#: (speed, the packaged human-like gait it starts from)
CASES = ((0.6, 0.7), (0.9, 0.8), (1.0, 0.8))
#: the margins of the re-solve (what a polish typically lost on the human-like gaits, with the
#: 50 % reserve make_gait adds)
EXTRA = {"cop_margin_m": 0.006, "impulse_friction_ratio": 0.003, "separation_mps": 3e-5}
BEFORE = {"linear_solver": "mumps", "mumps_pivot_order": 7}


def _case(model, speed, start):
    from walkbmi.gait import guess_from_gait, human_like_options, load_gait, normative_at
    from walkbmi.library import example_paths

    opts = human_like_options(speed, normative_at(speed)["step_length_m"])
    guess = guess_from_gait(load_gait(example_paths(start, human_like=True)["gait"], model))
    return opts, guess


def _solve(model, opts, guess, linear_solver):
    import walkbmi.gait.nlp as nlp_module

    saved = nlp_module.IPOPT_LINEAR_SOLVER
    nlp_module.IPOPT_LINEAR_SOLVER = linear_solver
    try:
        t = time.perf_counter()
        sol = nlp_module.GaitNLP(model, opts, guess=guess).solve()
        seconds = time.perf_counter() - t
    finally:
        nlp_module.IPOPT_LINEAR_SOLVER = saved
    s = sol.stats
    net = s["ipopt_seconds"] - s["solver_construction_seconds"]
    return sol, {"seconds": seconds, "iterations": s["iter_count"],
                 "construction_seconds": s["solver_construction_seconds"],
                 "seconds_per_iteration": net / max(s["iter_count"], 1)}


def main() -> dict:
    from walkbmi.gait import GaitNLP
    from walkbmi.gait.nlp import IPOPT_LINEAR_SOLVER
    from walkbmi.model import BipedModel

    model = BipedModel()
    result = {"machine": platform.processor() or platform.machine(), "ordering": {}}
    for speed, start in CASES:
        opts, guess = _case(model, speed, start)
        before_sol, before = _solve(model, opts, guess, BEFORE)
        now_sol, now = _solve(model, opts, guess, IPOPT_LINEAR_SOLVER)
        row = {"from_mps": start, "before": before, "now": now,
               "seconds_ratio": now["seconds"] / before["seconds"],
               "per_iteration_ratio": now["seconds_per_iteration"]
               / before["seconds_per_iteration"],
               "durations_difference_s": float(np.max(np.abs(now_sol.durations
                                                             - before_sol.durations)))}
        result["ordering"][f"{speed:.1f}"] = row
        print(f"ordering at {speed:.1f} m/s (from {start:.1f}): before {before['seconds']:.1f} s, "
              f"{before['iterations']} its, {1e3 * before['seconds_per_iteration']:.0f} ms/it; "
              f"now {now['seconds']:.1f} s, {now['iterations']} its, "
              f"{1e3 * now['seconds_per_iteration']:.0f} ms/it; ratio {row['seconds_ratio']:.2f} "
              f"(per iteration {row['per_iteration_ratio']:.2f}); durations differ by "
              f"{row['durations_difference_s']:.1e} s", flush=True)
    rows = result["ordering"].values()
    result["ordering_total_ratio"] = (sum(r["now"]["seconds"] for r in rows)
                                      / sum(r["before"]["seconds"] for r in rows))
    speed, start = CASES[1]
    opts, guess = _case(model, speed, start)
    nlp = GaitNLP(model, opts, guess=guess)
    nlp.solve()
    t = time.perf_counter()
    reused = nlp.solve(EXTRA)
    t_reused = time.perf_counter() - t
    t = time.perf_counter()
    fresh = GaitNLP(model, dataclasses.replace(opts, extra_margins=EXTRA), guess=guess).solve()
    t_fresh = time.perf_counter() - t
    diff = max(float(np.max(np.abs(reused.phases[i][k] - fresh.phases[i][k])))
               for i in (1, 2, 3) for k in ("q", "qd", "u"))
    result["resolve"] = {"speed_mps": speed, "fresh_seconds": t_fresh, "reused_seconds": t_reused,
                         "ratio": t_reused / t_fresh, "solution_difference": diff,
                         "fresh_construction_seconds":
                             fresh.stats["solver_construction_seconds"]}
    print(f"re-solve with more margin at {speed:.1f} m/s: fresh build {t_fresh:.1f} s "
          f"(construction {fresh.stats['solver_construction_seconds']:.1f} s), on the built NLP "
          f"{t_reused:.1f} s, ratio {t_reused / t_fresh:.2f}; solutions differ by {diff:.1e}")
    print(f"ordering, all cases: ratio {result['ordering_total_ratio']:.2f}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
