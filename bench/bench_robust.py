"""Benchmark of one robust (H-infinity) BMI iteration against one rho iteration, side by side.

Run with ``python bench/bench_robust.py`` (about 2 minutes on 2 cores; ``--quick``: one repeat).
Both iterations start from the packaged rho design on the packaged orbit and do the same work a
``walkbmi bmi`` iteration does, measured as medians of repeated runs in one process:

1. the sensitivities: ``Sensitivity.compute`` (A, A-bar) for rho, ``compute_disturbance``
   (A, A-bar, B, B-bar) for H-infinity;
2. one step: :func:`walkbmi.bmi.step.bmi_step` and :func:`walkbmi.bmi.robust.robust_step` with
   the conditioning cones and the gain penalty of :data:`walkbmi.bmi.BMI_DEFAULTS`;
3. the true value at the new xi: rho(A) for rho, the H-infinity norm of (A, B) for H-infinity.

The admissibility screen (16 five-step walks, the same for both objectives) is left out.
Goal (issue 15, speed goals live here, not in tests): one robust iteration <= 30 s on 2 cores;
the ratio to a rho iteration is reported beside it. The last line of stdout is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np

from bench_sensitivity import median_of  # one timer for the benchmarks (bench/ is on the script's path)
from walkbmi.bmi import BMI_DEFAULTS as D
from walkbmi.bmi import bmi_step, hinf_norm, performance_matrix, robust_step
from walkbmi.bmi.conditioning import gain_deviation, relative_gains
from walkbmi.control import default_xi_path, load_xi
from walkbmi.hybrid import HybridModel
from walkbmi.model import BipedModel
from walkbmi.poincare.orbit import default_orbit_path, load_orbit
from walkbmi.poincare.sensitivity import Sensitivity
from walkbmi.poincare.variational import PoincareJacobian

GOAL_ROBUST_S = 30.0
RHO_BOUND = 0.8


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one repeat")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else 3

    orbit = load_orbit(default_orbit_path(), HybridModel(BipedModel()))
    xi = load_xi(default_xi_path(), orbit)
    pj = PoincareJacobian.from_orbit(orbit)
    sens = Sensitivity(pj)
    sens.compute_disturbance(xi)  # warm-up: compiled functions loaded, not counted
    decoupling = relative_gains(pj, xi, every=D.decoupling_every)
    gains = gain_deviation(pj, xi, xi)  # as run_bmi: against the run's start
    C = performance_matrix(D.performance_weight)

    def rho_iteration():
        A, Abar = sens.compute(xi)
        step = bmi_step(A, Abar, eta_max=D.eta_max, decoupling=decoupling, gains=gains)
        return float(np.abs(np.linalg.eigvals(pj.jacobian(xi + step.dxi))).max())

    def hinf_iteration():
        A, Abar, B, Bbar = sens.compute_disturbance(xi)
        step = robust_step(A, Abar, B, Bbar, objective="hinf", rho_bound=RHO_BOUND,
                           eta_max=D.eta_max, decoupling=decoupling, gains=gains)
        A1, B1 = pj.jacobians(xi + step.dxi)
        return hinf_norm(A1, B1, C)

    A0, B0 = pj.jacobians(xi)
    t_rho, _, rho1 = median_of(rho_iteration, repeats)
    t_hinf, _, norm1 = median_of(hinf_iteration, repeats)
    out = {"rho_iteration_s": t_rho, "hinf_iteration_s": t_hinf, "ratio": t_hinf / t_rho,
           "goal_hinf_s": GOAL_ROBUST_S, "met": t_hinf <= GOAL_ROBUST_S,
           "rho_start": float(np.abs(np.linalg.eigvals(A0)).max()), "rho_after": rho1,
           "hinf_start": hinf_norm(A0, B0, C), "hinf_after": norm1, "repeats": repeats,
           "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"}
    print(f"one rho iteration   {t_rho:6.1f} s  (rho {out['rho_start']:.4f} -> {rho1:.4f})")
    print(f"one H-inf iteration {t_hinf:6.1f} s  (norm {out['hinf_start']:.1f} -> {norm1:.1f}); "
          f"ratio {out['ratio']:.2f}; goal <= {GOAL_ROBUST_S:.0f} s: "
          f"{'met' if out['met'] else 'missed'}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
