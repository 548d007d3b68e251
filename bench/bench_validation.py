"""Benchmark of the 100-step closed-loop validation and of one BMI iteration.

Run with ``python bench/bench_validation.py`` (about 2 minutes on 2 cores; ``--quick`` skips the
BMI iteration). Uses the committed orbit and xi*. Measured side by side in one run:

1. the compiled fixed-step rollout (:class:`walkbmi.control.rollout.Rollout`, 8th-order
   Runge-Kutta, h = 10 ms,
   with the admissibility check) for 100 steps from the documented perturbed start, after a
   warm-up step so that compilation (cached on disk) is not counted;
2. the reference simulator (:meth:`walkbmi.hybrid.simulator.HybridModel.simulate`: DOP853 at
   rtol 1e-10, the Python feedback ``ClosedLoop.controller``) for 3 steps of the same walk,
   per step; the two agree on the states (the largest difference at the section is printed);
3. one full BMI iteration on the default orbit (sensitivity + SDP + the true A of the new xi),
   the stage the issue bounds by 30 s (the paper: about 20 minutes per PENBMI solve).

Goals (issue 7 / issue 6): 100 steps in <= 10 s (>= 6x faster than real time at about 0.5 s of
walking per step); one BMI iteration <= 30 s. The last stdout line is one JSON object.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time

import numpy as np

from walkbmi.poincare.orbit import default_orbit_path, load_orbit
from walkbmi.control.params import xi0
from walkbmi.control.rollout import Rollout
from walkbmi.control.xifile import default_xi_path, load_xi
from walkbmi.hybrid import HybridModel
from walkbmi.model import BipedModel
from walkbmi.poincare import section
from walkbmi.poincare.map import poincare_map
from walkbmi.validation import Perturbation, perturbed_start, validate

GOAL_100_STEPS_S = 10.0
GOAL_BMI_ITERATION_S = 30.0


def main(quick: bool = False) -> dict:
    orbit = load_orbit(default_orbit_path(), HybridModel(BipedModel()))
    cl = orbit.closed_loop
    xi = load_xi(default_xi_path(), orbit)
    ro = Rollout(cl)
    ro._steppers  # compile (or load) once, not timed
    res = validate(orbit, xi, n_steps=100, rollout=ro)
    walked = float(res.trajectory.segments[-1].t[-1])
    out = {"rollout_100_steps_s": res.seconds, "walking_time_s": walked,
           "real_time_factor": walked / res.seconds, "status": res.status,
           "final_distance": res.final_distance}

    _, rec = poincare_map(cl, orbit.x_star, xi, record=True)
    x0 = perturbed_start(cl.hybrid, rec["start"][1], Perturbation())
    t0 = time.perf_counter()
    ref = cl.hybrid.simulate(x0, cl.controller(xi), n_steps=3)
    ref_per_step = (time.perf_counter() - t0) / 3
    fast = ro.simulate(x0, xi, 3)
    diffs = [np.abs(section.to_coordinates(a.x_minus) - section.to_coordinates(b.x_minus)).max()
             for a, b in zip(fast.events, ref.events) if a.source == 1]
    out.update(reference_per_step_s=ref_per_step, rollout_per_step_s=res.seconds / 100,
               speedup_vs_reference=ref_per_step / (res.seconds / 100),
               max_section_difference=float(max(diffs)) if diffs else None)

    if not quick:
        from walkbmi.bmi.conditioning import gain_deviation, relative_gains
        from walkbmi.bmi.step import bmi_step
        from walkbmi.poincare.sensitivity import Sensitivity
        from walkbmi.poincare.variational import PoincareJacobian

        pj = PoincareJacobian.from_orbit(orbit)
        sens = Sensitivity(pj)
        t0 = time.perf_counter()
        A, Abar = sens.compute(xi0())
        t_sens = time.perf_counter() - t0
        step = bmi_step(A, Abar, w=1000.0, eta_max=16.0,
                        decoupling=relative_gains(pj, xi0(), every=6), kappa=0.3,
                        gains=gain_deviation(pj, xi0(), xi0()), mu=1e-4)
        t1 = time.perf_counter()
        rho_true = float(np.abs(np.linalg.eigvals(pj.jacobian(xi0() + step.dxi))).max())
        t_true = time.perf_counter() - t1
        out.update(bmi_iteration_s=time.perf_counter() - t0, bmi_sensitivity_s=t_sens,
                   bmi_sdp_s=step.sdp_seconds, bmi_true_A_s=t_true,
                   bmi_alternations=step.alternations, bmi_rho_predicted=step.rho_predicted,
                   bmi_rho_true=rho_true)

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"100 steps (rollout, RK8 10 ms, admissibility checked): {out['rollout_100_steps_s']:.2f} s"
          f" for {walked:.1f} s of walking: {out['real_time_factor']:.1f}x real time "
          f"(goal <= {GOAL_100_STEPS_S:.0f} s)")
    print(f"reference simulator: {ref_per_step:.3f} s/step vs rollout "
          f"{out['rollout_per_step_s']:.3f} s/step: {out['speedup_vs_reference']:.1f}x; "
          f"largest section difference {out['max_section_difference']:.2e}")
    if not quick:
        print(f"one BMI iteration: {out['bmi_iteration_s']:.1f} s (sensitivity "
              f"{t_sens:.3f} s, SDP {step.sdp_seconds:.1f} s in {step.alternations} "
              f"alternations, true A {t_true:.3f} s; goal <= {GOAL_BMI_ITERATION_S:.0f} s); "
              f"rho predicted {step.rho_predicted:.4f}, true {rho_true:.4f}")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
