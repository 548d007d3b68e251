"""Benchmark of the compiled rollout: the previous RK4 (h = 1 ms) against Cooper-Verner RK8
(h = 10 ms, Henon event location), side by side in one run.

Run with ``python bench/bench_rollout.py`` (about 3 minutes on 2 cores; ``--quick`` skips the
comparison with the reference simulator). Uses the committed orbit and xi*. Measured:

1. CPU time of the process (robust on a shared machine; the least of two runs, alternated; the
   wall time is in the JSON too) of the 100-step validation walk (the timed part of
   :func:`walkbmi.validation.validate`: :func:`~walkbmi.validation.walk_from` the documented
   perturbed start, unilateral admissibility checked) with each integrator, after a warm-up
   step so that compilation (cached on disk) is not counted; the ratio old / new; the same
   without the admissibility check (the integrator alone);
2. the final-distance floor of each: 100 steps from the orbit's fixed point ``x*``; the section
   distance ``|sigma(x_100) - sigma(x*)|`` is the integrator's error floor (goal <= 1e-8);
3. against the reference simulator (:meth:`HybridModel.simulate`, adaptive DOP853, rtol 1e-10,
   and 1e-12 to resolve the rollouts' own errors), 10 steps from the documented perturbed start:
   the largest state difference on the section per step, and of the event times;
4. the accuracy of RK8's kept samples inside a phase (step ends, and the midpoint stage state
   of each long step): against stops (``t_stop``) at the same instants with h = 1 ms.

Goal (issue 13): >= 5x faster than RK4 at 1 ms with a floor no worse than 1e-8. The last stdout
line is one JSON object.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time

import numpy as np

from walkbmi.control.rollout import Rollout
from walkbmi.control.xifile import default_xi_path, load_xi
from walkbmi.hybrid import HybridModel
from walkbmi.model import BipedModel
from walkbmi.poincare import section
from walkbmi.poincare.map import poincare_map
from walkbmi.poincare.orbit import default_orbit_path, load_orbit
from walkbmi.validation import Perturbation, orbit_start, perturbed_start, walk_from

GOAL_RATIO = 5.0
GOAL_FLOOR = 1e-8
N_STEPS = 100
N_REFERENCE = 10
REPEATS = 2


def _floor(orbit, rollout, xi):
    z_star = section.to_coordinates(orbit.x_star)
    d = []
    t0 = time.process_time()
    rollout.simulate(orbit.x_star, xi, N_STEPS, check_admissibility=False,
                     on_section=lambda _k, x: d.append(
                         float(np.linalg.norm(section.to_coordinates(x) - z_star))))
    return d[-1], max(d), time.process_time() - t0


def _versus_reference(cl, rollouts, x0, xi, rtol):
    ref = cl.hybrid.simulate(x0, cl.controller(xi), n_steps=N_REFERENCE, rtol=rtol, atol=rtol,
                             check_admissibility=False)
    out = {}
    for name, ro in rollouts.items():
        fast = ro.simulate(x0, xi, N_REFERENCE, check_admissibility=False)
        pairs = list(zip(fast.events, ref.events))
        dx = [float(np.abs(a.x_minus - b.x_minus).max()) for a, b in pairs if a.source == 1]
        dt = [abs(a.t - b.t) for a, b in pairs]
        out[name] = {"max_section_difference": max(dx), "section_difference_per_step": dx,
                     "max_event_time_difference": max(dt), "status": fast.status}
    return ref.status, out


def _sample_error(cl, new, xi, x_start):
    """Largest state difference of the kept samples inside one phase-2 visit (step ends and
    long steps' midpoints) from stops at the same instants with h = 1 ms."""
    x2 = poincare_map(cl, x_start, xi, record=True)[1]["start"][2]
    seg, _, _ = new._phase(2, 0, 0.0, x2, xi, 2.0)
    fine = Rollout(cl, h=1e-3)
    errors = []
    for t, x in zip(seg.t[1:-1], seg.x[1:-1]):
        stop, _, _ = fine._phase(2, 0, 0.0, x2, xi, 2.0, t_stop=float(t))
        errors.append(float(np.abs(stop.x[-1] - x).max()))
    return max(errors)


def main(quick: bool = False) -> dict:
    orbit = load_orbit(default_orbit_path(), HybridModel(BipedModel()))
    cl = orbit.closed_loop
    xi = load_xi(default_xi_path(), orbit)
    old, new = Rollout(cl, h=1e-3, method="rk4"), Rollout(cl)
    for ro in (old, new):  # compile (or load) and warm up, not timed
        ro.simulate(orbit.x_star, xi, 1)
    out = {"old": {"method": "rk4", "h": old.h, "samples_every": old.samples_every},
           "new": {"method": "rk8", "h": new.h, "samples_every": new.samples_every}}
    x_validate = perturbed_start(cl.hybrid, orbit_start(orbit, xi), Perturbation())
    for _ in range(REPEATS):  # alternated, the least time of each kept: a shared machine
        for name, ro in (("old", old), ("new", new)):
            cpu = time.process_time()
            wall = time.perf_counter()
            traj, distances = walk_from(orbit, ro, x_validate, xi, N_STEPS)
            cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
            samples = sum(len(s.t) for s in traj.segments)
            spacing = max(float(np.diff(s.t).max()) for s in traj.segments if len(s.t) > 1)
            floor, worst, seconds = _floor(orbit, ro, xi)
            o = out[name]
            o.update(validate_100_steps_s=min(cpu, o.get("validate_100_steps_s", 1e9)),
                     validate_100_steps_wall_s=min(wall, o.get("validate_100_steps_wall_s", 1e9)),
                     status=traj.status, validate_final_distance=distances[-1],
                     samples=samples, max_sample_spacing_s=spacing, floor=floor,
                     max_distance_from_x_star=worst,
                     integrator_100_steps_s=min(seconds, o.get("integrator_100_steps_s", 1e9)))
    out["ratio_validate"] = out["old"]["validate_100_steps_s"] / out["new"]["validate_100_steps_s"]
    out["ratio_integrator"] = (out["old"]["integrator_100_steps_s"]
                               / out["new"]["integrator_100_steps_s"])

    _, rec = poincare_map(cl, orbit.x_star, xi, record=True)
    out["sample_error"] = _sample_error(cl, new, xi, orbit.x_star)
    if not quick:
        x0 = perturbed_start(cl.hybrid, rec["start"][1], Perturbation())
        for rtol, suffix in ((1e-10, ""), (1e-12, "_rtol_1e-12")):
            ref_status, vs = _versus_reference(cl, {"old": old, "new": new}, x0, xi, rtol)
            out["reference_status" + suffix] = ref_status
            for name in ("old", "new"):
                out[name].update({k + suffix: v for k, v in vs[name].items()})

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    for name in ("old", "new"):
        o = out[name]
        print(f"{name}: {o['method']} h = {o['h'] * 1e3:g} ms: validate 100 steps "
              f"{o['validate_100_steps_s']:.2f} s ({o['samples']} samples, spacing <= "
              f"{o['max_sample_spacing_s'] * 1e3:.2f} ms), integrator alone "
              f"{o['integrator_100_steps_s']:.2f} s; floor {o['floor']:.2e} (max "
              f"{o['max_distance_from_x_star']:.2e})" +
              ("" if quick else f"; vs reference (rtol 1e-10 / 1e-12): section "
               f"{o['max_section_difference']:.2e} / "
               f"{o['max_section_difference_rtol_1e-12']:.2e}, event times "
               f"{o['max_event_time_difference']:.2e} / "
               f"{o['max_event_time_difference_rtol_1e-12']:.2e} s"))
    print(f"ratio old/new: validate {out['ratio_validate']:.2f}x, integrator "
          f"{out['ratio_integrator']:.2f}x (goal >= {GOAL_RATIO:g}x); floor goal <= "
          f"{GOAL_FLOOR:g}; samples inside a phase within {out['sample_error']:.1e}")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
