"""Benchmark of the Poincare-map Jacobian A(xi): variational equations vs finite differences.

Run with ``python bench/bench_poincare.py`` (about 30 s on 2 cores). Everything uses the committed
orbit (``walkbmi/control/data/orbit_default.npz``) at its fixed point x*. Measured side by side in
one run:

1. :class:`walkbmi.poincare.variational.PoincareJacobian` setup (once per orbit: the reference
   closed-loop step, the xi-independent linearization pieces at the Gauss nodes, reset Jacobians,
   the section's tangent basis), after a warm-up construction so that compilation of the CasADi
   functions (cached on disk) is not counted;
2. A(xi) per xi, best of 5, at xi0 and at a random xi near xi0;
3. the central finite-difference Jacobian :func:`walkbmi.poincare.orbit.fd_section_jacobian`
   (42 closed-loop Poincare maps at rtol 1e-12), once, at xi0;
4. the speed ratios (finite differences / A per xi, and / (setup + A)) and the agreement
   ``|A - A_fd|_F / |A_fd|_F``.

Goals (``DESIGN.md``: speed goals live here, not in tests): A(xi) at least 10x faster than the
finite differences and at most 2 s per xi (the BMI loop evaluates it many times). A table is
printed, and the last line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time

import numpy as np

from walkbmi.poincare.orbit import default_orbit_path, fd_section_jacobian, load_orbit
from walkbmi.control.params import N_XI, xi0
from walkbmi.hybrid import HybridModel
from walkbmi.model import BipedModel
from walkbmi.poincare.variational import PoincareJacobian

REPEATS = 5
GOAL_RATIO = 10.0
GOAL_A_S = 2.0


def best_of(fn, repeats=REPEATS):
    """Smallest wall time of ``repeats`` calls of ``fn()`` and the last result."""
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> dict:
    model = BipedModel()
    orbit = load_orbit(default_orbit_path(), HybridModel(model))
    x0 = xi0()
    xi_rand = x0 + 0.1 * np.random.default_rng(0).normal(size=N_XI)

    t0 = time.perf_counter()
    PoincareJacobian.from_orbit(orbit).jacobian(x0)  # warm-up: compiles / loads cached functions
    first = time.perf_counter() - t0
    setup, pj = best_of(lambda: PoincareJacobian.from_orbit(orbit), repeats=2)
    t_a, A = best_of(lambda: pj.jacobian(x0))
    t_a_rand, A_rand = best_of(lambda: pj.jacobian(xi_rand))
    t0 = time.perf_counter()
    A_fd = fd_section_jacobian(orbit.closed_loop, orbit.x_star, x0)
    t_fd = time.perf_counter() - t0

    rel = float(np.linalg.norm(A - A_fd) / np.linalg.norm(A_fd))
    rho, rho_fd = (float(np.max(np.abs(np.linalg.eigvals(M)))) for M in (A, A_fd))
    r = {
        "first_construction_and_A_s": first,
        "setup_s": setup,
        "jacobian_s_per_xi": t_a,
        "jacobian_s_per_xi_random": t_a_rand,
        "setup_plus_one_jacobian_s": setup + t_a,
        "finite_difference_s": t_fd,
        "finite_difference_maps": 2 * A.shape[0],
        "ratio_per_xi": t_fd / t_a,
        "ratio_with_setup": t_fd / (setup + t_a),
        "relative_frobenius_error": rel,
        "max_abs_error": float(np.max(np.abs(A - A_fd))),
        "spectral_radius": rho,
        "spectral_radius_fd": rho_fd,
        "spectral_radius_random_xi": float(np.max(np.abs(np.linalg.eigvals(A_rand)))),
        "goal_ratio": GOAL_RATIO,
        "goal_jacobian_s": GOAL_A_S,
        "meets_ratio_goal_per_xi": t_fd / t_a >= GOAL_RATIO,
        "meets_ratio_goal_with_setup": t_fd / (setup + t_a) >= GOAL_RATIO,
        "meets_jacobian_time_goal": t_a <= GOAL_A_S,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                   f"Python {sys.version.split()[0]}",
    }
    return r


def table(r: dict) -> str:
    items = [
        ("PoincareJacobian setup (once per orbit), s", f"{r['setup_s']:.3f}"),
        ("  first construction + A incl. loading, s", f"{r['first_construction_and_A_s']:.3f}"),
        (f"A(xi0) per xi (best of {REPEATS}), s", f"{r['jacobian_s_per_xi']:.4f}"),
        (f"A(random xi) per xi (best of {REPEATS}), s", f"{r['jacobian_s_per_xi_random']:.4f}"),
        ("setup + one A, s", f"{r['setup_plus_one_jacobian_s']:.3f}"),
        (f"finite differences ({r['finite_difference_maps']} maps, once), s",
         f"{r['finite_difference_s']:.2f}"),
        (f"ratio FD / A per xi (goal >= {r['goal_ratio']:.0f}x)", f"{r['ratio_per_xi']:.0f}x"),
        ("ratio FD / (setup + A)", f"{r['ratio_with_setup']:.1f}x"),
        (f"A per xi vs goal ({r['goal_jacobian_s']:.0f} s)",
         f"{r['jacobian_s_per_xi'] / r['goal_jacobian_s']:.3f}x"),
        ("|A - A_fd|_F / |A_fd|_F", f"{r['relative_frobenius_error']:.2e}"),
        ("max |A - A_fd|", f"{r['max_abs_error']:.2e}"),
        ("rho(A(xi0)): variational / FD",
         f"{r['spectral_radius']:.5f} / {r['spectral_radius_fd']:.5f}"),
    ]
    lines = [f"{'quantity':<48}{'value':>20}"]
    lines += [f"{a:<48}{b:>20}" for a, b in items]
    return "\n".join(lines)


if __name__ == "__main__":
    res = main()
    print(f"walkbmi Poincare Jacobian benchmark ({res['machine']})")
    print(table(res))
    print(json.dumps(res))
