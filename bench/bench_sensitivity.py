"""Benchmark of the sensitivity A-bar(xi) = dA/dxi (21x21x275): reverse accumulation vs the
forward propagation of dPhi vs central finite differences of A(xi).

Run with ``python bench/bench_sensitivity.py`` (about 80 s on 2 cores; ``--quick``: fewer
repeats and one finite-difference pass, about 30 s). Everything uses the committed orbit
(``walkbmi/control/data/orbit_default.npz``) at one xi near xi0 (``xi0 + 0.05 N(0, 1)``,
seed 0). Measured side by side in one run, as medians of repeated calls:

1. :class:`walkbmi.poincare.variational.PoincareJacobian` setup (once per orbit), after a
   warm-up construction so that loading the compiled CasADi functions is not counted;
2. (a) :meth:`walkbmi.poincare.sensitivity.Sensitivity.compute`, the fast A-bar (the rank-1
   structure of the stage derivatives and reverse/outer-product accumulation);
3. (b) :meth:`~walkbmi.poincare.sensitivity.Sensitivity.compute_forward`, the same derivative
   by propagating the full n_p x 28 x 28 dPhi through every Gauss step;
4. (c) central finite differences of ``pj.jacobian`` (the variational A) in each of the 275
   parameters, step 1e-5 (550 evaluations of A);
5. agreement: ``|Abar_a - Abar_b|_F / |Abar_b|_F``, the largest relative error of ``Abar v``
   against the finite differences over 10 random unit directions v (as the test does, but with
   the full finite-difference matrix) and the Frobenius relative error against (c).

Goals (speed goals live here, not in tests): (c)/(a) >= 50, (b)/(a) >= 5 and (a) <= 0.15 s.
A table is printed, and the last line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from walkbmi.poincare.orbit import default_orbit_path, load_orbit
from walkbmi.control.params import N_XI, xi0
from walkbmi.hybrid import HybridModel
from walkbmi.model import BipedModel
from walkbmi.poincare.sensitivity import Sensitivity
from walkbmi.poincare.variational import PoincareJacobian

FD_STEP = 1e-5
N_DIRECTIONS = 10
GOAL_FD_RATIO = 50.0
GOAL_FORWARD_RATIO = 5.0
GOAL_FAST_S = 0.15


def median_of(fn, repeats):
    """Median wall time of ``repeats`` calls of ``fn()``, all the times, and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), times, out


def fd_abar(pj, xi, h=FD_STEP):
    """Central differences of A(xi) in every parameter: 21 x 21 x 275."""
    out = np.empty(pj.jacobian(xi).shape + (N_XI,))
    for k in range(N_XI):
        e = np.zeros(N_XI)
        e[k] = h
        out[:, :, k] = (pj.jacobian(xi + e) - pj.jacobian(xi - e)) / (2 * h)
    return out


def main(quick: bool = False) -> dict:
    rep_fast = 5 if quick else 9
    rep_slow = 3 if quick else 5
    rep_fd = 1 if quick else 3
    model = BipedModel()
    orbit = load_orbit(default_orbit_path(), HybridModel(model))
    xi = xi0() + 0.05 * np.random.default_rng(0).normal(size=N_XI)

    t0 = time.perf_counter()
    PoincareJacobian.from_orbit(orbit).jacobian(xi)  # warm-up: compiles / loads cached functions
    first = time.perf_counter() - t0
    setup, setup_times, pj = median_of(lambda: PoincareJacobian.from_orbit(orbit), 1 + (not quick))

    sens = Sensitivity(pj)
    t0 = time.perf_counter()
    sens.compute(xi)  # first call also stacks the xi-independent node pieces
    t_first = time.perf_counter() - t0
    t_fast, fast_times, (A, Abar) = median_of(lambda: sens.compute(xi), rep_fast)
    t_fwd, fwd_times, (A_fwd, Abar_fwd) = median_of(lambda: sens.compute_forward(xi), rep_slow)
    t_fd, fd_times, Abar_fd = median_of(lambda: fd_abar(pj, xi), rep_fd)
    t_jac, _, A_var = median_of(lambda: pj.jacobian(xi), rep_fast)

    rng = np.random.default_rng(3)
    dir_errs = []
    for _ in range(N_DIRECTIONS):
        v = rng.normal(size=N_XI)
        v /= np.linalg.norm(v)
        fd = Abar_fd @ v
        dir_errs.append(float(np.linalg.norm(Abar @ v - fd) / np.linalg.norm(fd)))
    r = {
        "quick": quick,
        "xi": "xi0 + 0.05 N(0,1), seed 0",
        "first_construction_and_A_s": first,
        "setup_s": setup,
        "setup_s_all": setup_times,
        "fast_first_call_s": t_first,
        "fast_s": t_fast,
        "fast_s_all": fast_times,
        "forward_s": t_fwd,
        "forward_s_all": fwd_times,
        "finite_difference_s": t_fd,
        "finite_difference_s_all": fd_times,
        "finite_difference_jacobians": 2 * N_XI,
        "jacobian_s": t_jac,
        "ratio_fd_over_fast": t_fd / t_fast,
        "ratio_forward_over_fast": t_fwd / t_fast,
        "rel_frobenius_fast_vs_forward": float(np.linalg.norm(Abar - Abar_fwd)
                                               / np.linalg.norm(Abar_fwd)),
        "max_abs_A_fast_vs_forward": float(np.max(np.abs(A - A_fwd))),
        "max_abs_A_fast_vs_jacobian": float(np.max(np.abs(A - A_var))),
        "max_rel_error_fast_vs_fd_directions": max(dir_errs),
        "rel_frobenius_fast_vs_fd": float(np.linalg.norm(Abar - Abar_fd)
                                          / np.linalg.norm(Abar_fd)),
        "goal_fd_ratio": GOAL_FD_RATIO,
        "goal_forward_ratio": GOAL_FORWARD_RATIO,
        "goal_fast_s": GOAL_FAST_S,
        "meets_fd_ratio_goal": t_fd / t_fast >= GOAL_FD_RATIO,
        "meets_forward_ratio_goal": t_fwd / t_fast >= GOAL_FORWARD_RATIO,
        "meets_fast_time_goal": t_fast <= GOAL_FAST_S,
        "repeats": {"fast": rep_fast, "forward": rep_slow, "finite_differences": rep_fd},
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                   f"Python {sys.version.split()[0]}",
    }
    return r


def table(r: dict) -> str:
    n = r["repeats"]
    items = [
        ("PoincareJacobian setup (once per orbit), s", f"{r['setup_s']:.3f}"),
        ("  first construction + A incl. loading, s", f"{r['first_construction_and_A_s']:.3f}"),
        ("A(xi), variational, s", f"{r['jacobian_s']:.4f}"),
        ("(a) fast A-bar, first call, s", f"{r['fast_first_call_s']:.4f}"),
        (f"(a) fast A-bar (median of {n['fast']}), s", f"{r['fast_s']:.4f}"),
        (f"(b) compute_forward (median of {n['forward']}), s", f"{r['forward_s']:.3f}"),
        (f"(c) FD of A, {r['finite_difference_jacobians']} A's (median of "
         f"{n['finite_differences']}), s", f"{r['finite_difference_s']:.2f}"),
        (f"ratio (c)/(a) (goal >= {r['goal_fd_ratio']:.0f}x)", f"{r['ratio_fd_over_fast']:.0f}x"),
        (f"ratio (b)/(a) (goal >= {r['goal_forward_ratio']:.0f}x)",
         f"{r['ratio_forward_over_fast']:.1f}x"),
        (f"(a) vs goal ({r['goal_fast_s']:.2f} s)", f"{r['fast_s'] / r['goal_fast_s']:.3f}x"),
        ("|Abar_a - Abar_b|_F / |Abar_b|_F", f"{r['rel_frobenius_fast_vs_forward']:.2e}"),
        ("max |A_a - A(xi)|", f"{r['max_abs_A_fast_vs_jacobian']:.2e}"),
        (f"max over {N_DIRECTIONS} directions |(a - c) v| / |c v|",
         f"{r['max_rel_error_fast_vs_fd_directions']:.2e}"),
        ("|Abar_a - Abar_c|_F / |Abar_c|_F", f"{r['rel_frobenius_fast_vs_fd']:.2e}"),
    ]
    w = max(len(a) for a, _ in items) + 2
    lines = [f"{'quantity':<{w}}{'value':>14}"]
    lines += [f"{a:<{w}}{b:>14}" for a, b in items]
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    res = main(quick=ap.parse_args().quick)
    print(f"walkbmi sensitivity benchmark ({res['machine']})")
    print(table(res))
    print(json.dumps(res))
