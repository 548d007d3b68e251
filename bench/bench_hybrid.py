"""Benchmark of the hybrid simulator: one phase and one step of the 28-state closed loop.

Run with ``python bench/bench_hybrid.py`` (about 15 s on 2 cores). Everything uses the demo walker
of ``examples/demo_walker.py`` (``demo_walk_start``, a SIMBICON-like joint PD feedback, Python) and
``rtol = atol = 1e-10`` (the simulator's default). Measured side by side in one run:

1. microseconds per call of the pieces of the right-hand side at states of the demo trajectory:
   the constrained dynamics (4) of each phase (compiled C), the demo feedback (Python), and the
   whole right-hand side as the simulator builds it;
2. one phase: the flat-foot phase (2) from the demo's post-toe-strike state to the heel-lift guard,
   with ``solve_ivp`` (DOP853) and the guard and fall events, as the simulator integrates a phase:
   right-hand-side evaluations, wall time, evaluations per second;
3. one full step (heel-roll, toe strike, flat-foot, heel lift, toe-roll, swing-heel strike) by
   :meth:`HybridModel.simulate`, with and without the admissibility report, and a few steps in a
   row: seconds per simulated step and the extrapolated 100-step time.

Goals (``DESIGN.md``: speed goals live here, not in tests): one step in <= 100 ms of compute and
100 steps in <= 10 s. Each timing is the best of a few repeats (``time.perf_counter``). A table is
printed, and the last line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

from walkbmi.coordinates import N_Q
from walkbmi.hybrid import guards as G
from walkbmi.model import BipedModel

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples"))
from demo_walker import demo_walk_start  # noqa: E402  (an example, not part of the library)

RTOL = ATOL = 1e-10
REPEATS = 3
N_CALLS = 2000
MULTI_STEPS = 5
GOAL_STEP_S = 0.1
GOAL_100_STEPS_S = 10.0


def best_of(fn, repeats=REPEATS):
    """Smallest wall time of ``repeats`` calls of ``fn()`` and the last result."""
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def per_call_us(fn, args_list, repeats=REPEATS) -> float:
    """Best-of-repeats mean microseconds of ``fn(*args)`` over ``args_list``."""
    def run():
        for a in args_list:
            fn(*a)
    t, _ = best_of(run, repeats)
    return 1e6 * t / len(args_list)


def make_rhs(hybrid, phase, controller, counter):
    """The simulator's right-hand side of one phase (controller call, checks, dynamics (4))."""
    dom = hybrid.domains[phase]

    def rhs(t, x):
        counter[0] += 1
        u = hybrid._controller_call(controller, phase, t, x)
        qdd, _ = dom.dynamics(x[:N_Q], x[N_Q:], u)
        return np.concatenate([x[N_Q:], qdd])
    return rhs


def integrate_phase(hybrid, phase, x0, controller, max_time=2.0):
    """One phase as the simulator integrates it: DOP853, guard + fall events, dense output."""
    count = [0]
    rhs = make_rhs(hybrid, phase, controller, count)
    guard = hybrid.guards[phase]
    events = [G.as_solve_ivp_event(guard.value, guard.direction)]
    falls = hybrid.fall_margins[phase]
    events += [G.as_solve_ivp_event(lambda x, k=k: falls.values(x)[k], -1)
               for k in range(len(falls.names))]
    sol = solve_ivp(rhs, (0.0, max_time), x0, method="DOP853", rtol=RTOL, atol=ATOL,
                    events=events, dense_output=True)
    hit = bool(len(sol.t_events[0]))
    return {"rhs_evaluations": count[0], "phase_duration_s": float(sol.t[-1]),
            "guard_hit": hit, "integrator_steps": int(len(sol.t) - 1)}


def main() -> dict:
    model = BipedModel()
    hybrid, x0, controller = demo_walk_start(model)
    # bilateral: the demo walker is not admissible (its toe strike would pull); timing only
    traj = hybrid.simulate(x0, controller, n_steps=1, rtol=RTOL, atol=ATOL, bilateral=True)
    if traj.status != "completed":
        raise SystemExit(f"demo step did not complete: {traj.status} {traj.reason}")
    seg = {s.phase: s for s in traj.segments}
    toe = next(e for e in traj.events if e.kind == "toe strike")

    # 1. pieces of the right-hand side
    rng = np.random.default_rng(0)
    results = {}
    for phase in (1, 2, 3):
        xs, us = seg[phase].x, seg[phase].u
        idx = rng.integers(0, len(xs), N_CALLS)
        dom = hybrid.domains[phase]
        results[f"dynamics_phase{phase}_us"] = per_call_us(
            dom.dynamics, [(xs[i][:N_Q], xs[i][N_Q:], us[i]) for i in idx])
        results[f"controller_phase{phase}_us"] = per_call_us(
            controller, [(phase, 0.0, xs[i]) for i in idx])
        rhs = make_rhs(hybrid, phase, controller, [0])
        results[f"rhs_phase{phase}_us"] = per_call_us(rhs, [(0.0, xs[i]) for i in idx])
    xs = seg[2].x
    results["phasing_variable_us"] = per_call_us(controller.phasing,
                                                 [(xs[i],) for i in rng.integers(0, len(xs),
                                                                                  N_CALLS)])

    # 2. one phase: flat-foot from the post-toe-strike state to heel lift
    t_phase, info = best_of(lambda: integrate_phase(hybrid, 2, toe.x_plus, controller))
    results.update({"phase2_wall_s": t_phase, "phase2_rhs_evaluations": info["rhs_evaluations"],
                    "phase2_simulated_s": info["phase_duration_s"],
                    "phase2_integrator_steps": info["integrator_steps"],
                    "phase2_guard_hit": info["guard_hit"],
                    "phase2_rhs_per_s": info["rhs_evaluations"] / t_phase})

    # 3. one full step, with and without the admissibility report; several steps in a row
    t_step, tr = best_of(lambda: hybrid.simulate(x0, controller, n_steps=1, rtol=RTOL,
                                                 atol=ATOL, bilateral=True))
    n_rhs = sum(s.rhs_evaluations for s in tr.segments)
    t_bare, _ = best_of(lambda: hybrid.simulate(x0, controller, n_steps=1, rtol=RTOL, atol=ATOL,
                                                check_admissibility=False, bilateral=True))
    t_multi, trm = best_of(lambda: hybrid.simulate(x0, controller, n_steps=MULTI_STEPS,
                                                   rtol=RTOL, atol=ATOL, bilateral=True),
                           repeats=2)
    steps_done = max(trm.steps_completed, 1)
    per_step_multi = t_multi / steps_done
    results.update({
        "step_wall_s": t_step, "step_wall_no_admissibility_s": t_bare,
        "step_rhs_evaluations": n_rhs, "step_rhs_per_s": n_rhs / t_step,
        "step_simulated_s": float(tr.segments[-1].t[-1]),
        "step_events": [e.kind for e in tr.events],
        "multi_steps_requested": MULTI_STEPS, "multi_steps_completed": trm.steps_completed,
        "multi_wall_s": t_multi, "seconds_per_step": per_step_multi,
        "extrapolated_100_steps_s": 100 * per_step_multi,
    })
    rhs_us = np.mean([results[f"rhs_phase{p}_us"] for p in (1, 2, 3)])
    dyn_us = np.mean([results[f"dynamics_phase{p}_us"] for p in (1, 2, 3)])
    results["step_rhs_time_s"] = n_rhs * rhs_us * 1e-6
    results["step_dynamics_only_floor_s"] = n_rhs * dyn_us * 1e-6
    results["step_integrator_overhead_s"] = t_bare - results["step_rhs_time_s"]
    results["goal_step_s"] = GOAL_STEP_S
    results["goal_100_steps_s"] = GOAL_100_STEPS_S
    results["step_vs_goal"] = t_step / GOAL_STEP_S
    results["100_steps_vs_goal"] = results["extrapolated_100_steps_s"] / GOAL_100_STEPS_S
    results["machine"] = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, " \
                         f"Python {sys.version.split()[0]}"
    return results


def table(r: dict) -> str:
    rows = [("rhs piece (us per call)", "phase 1", "phase 2", "phase 3")]
    for name in ("dynamics", "controller", "rhs"):
        rows.append((f"  {name}",) + tuple(f"{r[f'{name}_phase{p}_us']:.1f}" for p in (1, 2, 3)))
    lines = [f"{a:<30}{b:>10}{c:>10}{d:>10}" for a, b, c, d in rows]
    lines.append(f"  phasing variable s(x): {r['phasing_variable_us']:.1f} us")
    lines.append("")
    lines.append(f"{'quantity':<48}{'value':>14}")
    items = [
        ("phase 2 (flat-foot): simulated s", f"{r['phase2_simulated_s']:.3f}"),
        ("phase 2: rhs evaluations", f"{r['phase2_rhs_evaluations']}"),
        ("phase 2: integrator steps", f"{r['phase2_integrator_steps']}"),
        ("phase 2: wall s", f"{r['phase2_wall_s']:.4f}"),
        ("phase 2: rhs evaluations per s", f"{r['phase2_rhs_per_s']:.0f}"),
        ("one step: simulated s", f"{r['step_simulated_s']:.3f}"),
        ("one step: rhs evaluations", f"{r['step_rhs_evaluations']}"),
        ("one step: wall s (with admissibility)", f"{r['step_wall_s']:.4f}"),
        ("one step: wall s (no admissibility)", f"{r['step_wall_no_admissibility_s']:.4f}"),
        ("one step: rhs evaluations per s", f"{r['step_rhs_per_s']:.0f}"),
        ("one step: time in the rhs (evaluations x us)", f"{r['step_rhs_time_s']:.4f}"),
        ("one step: of which the dynamics (4) alone", f"{r['step_dynamics_only_floor_s']:.4f}"),
        ("one step: solve_ivp + events + sampling", f"{r['step_integrator_overhead_s']:.4f}"),
        (f"{r['multi_steps_completed']} steps in a row: wall s", f"{r['multi_wall_s']:.3f}"),
        ("seconds per simulated step", f"{r['seconds_per_step']:.4f}"),
        ("extrapolated 100 steps, s", f"{r['extrapolated_100_steps_s']:.1f}"),
        (f"step vs goal ({r['goal_step_s']:.1f} s)", f"{r['step_vs_goal']:.2f}x"),
        (f"100 steps vs goal ({r['goal_100_steps_s']:.0f} s)", f"{r['100_steps_vs_goal']:.2f}x"),
    ]
    lines += [f"{a:<48}{b:>14}" for a, b in items]
    return "\n".join(lines)


if __name__ == "__main__":
    res = main()
    print(f"walkbmi hybrid simulator benchmark (rtol = atol = {RTOL:g}; {res['machine']})")
    print(table(res))
    print(json.dumps(res))
