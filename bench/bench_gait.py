"""Benchmark of gait generation: the collocation NLP (IPOPT) and the polish, against FROST.

Run with ``python bench/bench_gait.py`` (about 2-3 minutes on 2 cores); ``--speeds 0.6 0.8 1.0``
adds other speeds (each from the built-in guess, a few minutes more each). For every speed it runs
:func:`walkbmi.gait.generate.make_gait`, which solves :func:`walkbmi.gait.nlp.solve_gait` from
the built-in kinematic guess and then polishes and verifies the orbit, and reports:

* IPOPT iterations and the NLP's solve seconds (``solve_seconds``: setup + IPOPT), goal <= 60 s;
* the time split: function evaluations (the sum of CasADi's ``t_wall_nlp_*``: objective,
  constraints, gradient, constraint Jacobian, Lagrangian Hessian), IPOPT's own work including the
  MUMPS linear solver (``ipopt_seconds`` minus the evaluations) and the NLP setup (building the
  CasADi Opti problem, ``setup_seconds``). CasADi builds the solver lazily inside
  ``Opti.solve`` (``expand=True``: MX -> SX, derivative functions), so ``ipopt_seconds`` also
  holds that construction; it is estimated from the time at which the iteration callback first
  fires (iteration 0, which adds one evaluation) and reported separately, with IPOPT's internal
  time net of it;
* the seconds after the NLP (``make_gait`` total minus the solve: re-simulation of the
  collocation, the Newton polish, the exact samples and the final verification), and the Newton
  polish alone;
* the ratio to FROST's reported 323 s per 3D gait (23-DOF DURUS, Hereid & Ames, FROST, IROS 2017)
  as ``solve_seconds / 323`` (below 1: faster). The robots differ (14 vs 23 DOF, here 3 phases),
  so this is an anchor, not a like-for-like comparison.

A table is printed, and the last line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

FROST_SECONDS = 323.0  # FROST, 3D gait of the 23-DOF DURUS
GOAL_SECONDS = 60.0
EVALUATIONS = ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f", "t_wall_nlp_jac_g",
               "t_wall_nlp_hess_l")


def bench_speed(model, speed: float) -> dict:
    """make_gait at one speed from the built-in guess; the figures of its NLP and polish."""
    from walkbmi.gait.generate import make_gait
    from walkbmi.gait.nlp import GaitOptions

    out = {"speed_mps": speed}
    first = []

    def progress(_it, _obj):
        if not first:
            first.append(time.perf_counter())

    t0 = time.perf_counter()
    try:
        gait = make_gait(model, GaitOptions(speed=speed), progress=progress,
                         log=lambda _msg: None)
    except Exception as exc:  # noqa: BLE001 - a failed speed is reported, not fatal
        out.update(ok=False, error=f"{type(exc).__name__}: {exc}",
                   wall_seconds=time.perf_counter() - t0)
        return out
    wall = time.perf_counter() - t0
    md = gait.metadata
    s = md["solver"]
    evaluations = sum(s[k] for k in EVALUATIONS)
    total = md["total_seconds"]
    to_first = first[0] - t0 if first else float("nan")
    construction = to_first - s["setup_seconds"]
    out.update(
        ok=True, status=s["return_status"], iterations=s["iter_count"],
        solve_seconds=s["solve_seconds"], ipopt_seconds=s["ipopt_seconds"],
        setup_seconds=s["setup_seconds"], evaluation_seconds=evaluations,
        evaluation_split={k.removeprefix("t_wall_nlp_"): s[k] for k in EVALUATIONS},
        ipopt_internal_seconds=s["ipopt_seconds"] - evaluations,
        first_iteration_after_seconds=to_first, solver_construction_seconds=construction,
        ipopt_internal_net_seconds=s["ipopt_seconds"] - evaluations - construction,
        seconds_per_iteration=s["solve_seconds"] / max(s["iter_count"], 1),
        after_nlp_seconds=total - s["solve_seconds"], polish_newton_seconds=md["polish"]["seconds"],
        polish_iterations=md["polish"]["iterations"], polish_residual=md["polish"]["residual"],
        make_gait_seconds=total, wall_seconds=wall,
        periodicity_error=md["verification"]["periodicity_error"],
        step_length_m=md["step_length_m"], durations_s=md["durations_s"],
        frost_ratio=s["solve_seconds"] / FROST_SECONDS,
        goal_met=s["solve_seconds"] <= GOAL_SECONDS)
    return out


def print_table(results: list) -> None:
    rows = [("speed [m/s]", lambda r: f"{r['speed_mps']:.2f}"),
            ("IPOPT status", lambda r: r["status"]),
            ("IPOPT iterations", lambda r: f"{r['iterations']}"),
            ("NLP solve [s] (goal <= 60)", lambda r: f"{r['solve_seconds']:.1f}"),
            ("  setup (build Opti) [s]", lambda r: f"{r['setup_seconds']:.1f}"),
            ("  IPOPT call [s]", lambda r: f"{r['ipopt_seconds']:.1f}"),
            ("    function evaluations [s]", lambda r: f"{r['evaluation_seconds']:.1f}"),
            ("      of which Jacobian [s]", lambda r: f"{r['evaluation_split']['jac_g']:.1f}"),
            ("      of which Hessian [s]", lambda r: f"{r['evaluation_split']['hess_l']:.1f}"),
            ("    IPOPT internal incl. MUMPS [s]", lambda r: f"{r['ipopt_internal_seconds']:.1f}"),
            ("      of which solver construction [s]",
             lambda r: f"{r['solver_construction_seconds']:.1f}"),
            ("      net IPOPT + MUMPS [s]", lambda r: f"{r['ipopt_internal_net_seconds']:.1f}"),
            ("  per iteration [ms]", lambda r: f"{1e3 * r['seconds_per_iteration']:.0f}"),
            ("after the NLP (make_gait - solve) [s]", lambda r: f"{r['after_nlp_seconds']:.1f}"),
            ("  Newton polish [s]", lambda r: f"{r['polish_newton_seconds']:.1f}"),
            ("  polish iterations / residual",
             lambda r: f"{r['polish_iterations']} / {r['polish_residual']:.1e}"),
            ("make_gait total [s]", lambda r: f"{r['make_gait_seconds']:.1f}"),
            ("re-simulated periodicity error", lambda r: f"{r['periodicity_error']:.1e}"),
            (f"NLP / FROST {FROST_SECONDS:.0f} s", lambda r: f"{r['frost_ratio']:.3f}"),
            ("NLP goal met", lambda r: "yes" if r["goal_met"] else "NO")]
    ok = [r for r in results if r["ok"]]
    width = max(len(name) for name, _ in rows)
    for name, fmt in rows:
        print(f"{name:<{width}}  " + "  ".join(f"{fmt(r):>16}" for r in ok))
    for r in results:
        if not r["ok"]:
            print(f"speed {r['speed_mps']} m/s FAILED after {r['wall_seconds']:.0f} s: "
                  f"{r['error']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", type=float, nargs="*", default=None,
                    help="speeds in m/s (default 0.8 only; bare --speeds: 0.6 0.8 1.0)")
    args = ap.parse_args(argv)
    speeds = [0.8] if args.speeds is None else (args.speeds or [0.6, 0.8, 1.0])

    import casadi

    from walkbmi.model import BipedModel

    t0 = time.perf_counter()
    model = BipedModel()
    load_seconds = time.perf_counter() - t0
    results = []
    for v in speeds:
        print(f"make_gait at {v} m/s ...", file=sys.stderr, flush=True)
        results.append(bench_speed(model, v))
    print_table(results)
    summary = {"results": results, "model_load_seconds": load_seconds,
               "frost_seconds": FROST_SECONDS, "goal_seconds": GOAL_SECONDS,
               "machine": {"python": platform.python_version(), "casadi": casadi.__version__,
                           "cpus": os.cpu_count(), "platform": platform.platform()}}
    print(json.dumps(summary))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
