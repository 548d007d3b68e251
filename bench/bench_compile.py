"""Benchmark of the first compile of a closed loop: the functions one phase needed before (four
copies of the closed loop's C at plain -O1) against what it compiles now (one function of the
closed loop and its controller on a Chebyshev piece, the rk8 stepper linked to it;
walkbmi.compiled.FLAGS).

Run with ``python bench/bench_compile.py [--phases 1,2,3]`` (about 2 minutes per phase on 2 cores;
it compiles into a temporary cache, one function at a time, so the seconds are each function's
own). Before: ``fcl`` (the closed loop over the whole desired evolution, piece chosen by
``if_else``), ``ctl`` (controller and outputs), ``forces`` (controller and contact forces) and
``rk8`` (the stepper, with the closed loop's C inside it). Now: ``fcl`` (the closed loop, the
controller and the contact forces in one function) on one piece, and ``rk8`` calling its
library. It also times a call of the
closed loop and of one rk8 step both ways and reports how far their results differ. The last line
of stdout is one JSON object with every number.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import numpy as np


def _timed_compile(fn, links=(), flags=None):
    from walkbmi.compiled import FLAGS, compile_library

    t0 = time.perf_counter()
    lib = compile_library(fn, flags=FLAGS if flags is None else flags, links=links)
    return lib, time.perf_counter() - t0


def best_call_seconds(call, n=300, repeats=5):
    """The best mean seconds of ``call`` over ``repeats`` runs of ``n`` calls."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            call()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def bench_phase(i):
    import casadi as ca

    import walkbmi.control.rollout as rollout_module
    from walkbmi.compiled import CompiledFunction
    from walkbmi.control import Rollout, xi0
    from walkbmi.hybrid import HybridModel
    from walkbmi.model import BipedModel
    from walkbmi.poincare.orbit import default_orbit_path, load_orbit

    model = BipedModel(compile=False)  # the CasADi functions only: this script compiles them
    orbit = load_orbit(default_orbit_path(), HybridModel(model))
    cl = orbit.closed_loop
    # the previous functions: the whole desired evolution as the symbol p
    _, _, u_sym, _, lam = cl.hybrid.domains[i].sx_dynamics()
    gamma = cl.sx_control(i)
    whole = [cl.x_sx, cl.xi_sx, cl.p_sx]
    before = {"fcl": ca.Function(f"b_fcl{i}", whole, [cl.sx_closed_loop(i)]),
              "ctl": ca.Function(f"b_ctl{i}", whole, list(cl._sx[i][:4])),
              "forces": ca.Function(f"b_forces{i}", whole,
                                    [gamma, ca.substitute(lam, u_sym, gamma)])}
    captured = {}

    def capture(fns, compile=True, links=()):  # the steppers Rollout builds, not compiled here
        for fn in fns:
            captured[fn.name()] = (fn, tuple(links))
        return [CompiledFunction(fn, compile=False) for fn in fns]

    real = rollout_module.compile_all
    rollout_module.compile_all = capture
    try:
        Rollout(cl)._rk8_steppers  # the closed loop inside (cl.rhs is not compiled here)
        inline = {k: v[0] for k, v in captured.items()}
    finally:
        rollout_module.compile_all = real
    before["rk8"] = next(fn for name, fn in inline.items() if name.startswith(f"rk8_{i}_"))

    out = {"phase": i, "before_s": {}, "now_s": {}}
    libs = {}
    for kind, fn in before.items():
        libs[("before", kind)], out["before_s"][kind] = _timed_compile(fn, flags=("-O1",))
    # now: the piece functions, then the stepper linked to the closed loop's library
    piece = cl.rhs(i).fn  # the flow, the controller and the forces: one function
    libs[("now", "fcl")], out["now_s"]["fcl"] = _timed_compile(piece)
    fcl_now = CompiledFunction(piece, library=libs[("now", "fcl")])
    captured.clear()
    rollout_module.compile_all = capture
    try:
        external = ca.external(piece.name(), str(libs[("now", "fcl")]))
        args = [ca.MX.sym(f"a{k}", external.sparsity_in(k)) for k in range(external.n_in())]
        flow = ca.Function("flow", args, [external(*args)[0]])  # as ClosedLoop.rhs_casadi
        uncompiled = cl.rhs_casadi  # the model is not compiled: the other phases' SX flow
        cl.rhs_casadi = lambda j: (flow, ()) if j == i else uncompiled(j)
        Rollout(cl)._rk8_steppers
    finally:
        rollout_module.compile_all = real
        del cl.rhs_casadi
    rk8_now = next(fn for name, (fn, _) in captured.items() if name.startswith(f"rk8_{i}_"))
    libs[("now", "rk8")], out["now_s"]["rk8"] = _timed_compile(
        rk8_now, links=(libs[("now", "fcl")],))
    out["before_total_s"] = sum(out["before_s"].values())
    out["now_total_s"] = sum(out["now_s"].values())
    out["compile_ratio_now_to_before"] = out["now_total_s"] / out["before_total_s"]

    # calls: the closed loop, and one rk8 step of 10 ms in time, at states along the orbit
    rng = np.random.default_rng(0)
    xi = xi0() + 0.05 * rng.normal(size=xi0().size)
    pieces = cl.pieces[i]
    f_before = CompiledFunction(before["fcl"], library=libs[("before", "fcl")])
    s_before = CompiledFunction(before["rk8"], library=libs[("before", "rk8")])
    s_now = CompiledFunction(rk8_now, library=libs[("now", "rk8")])
    x = orbit.x_star
    p = pieces.values_at(x)
    w = np.array([1.0, 0.0, 0.0])
    out["fcl_call_us"] = {"before": 1e6 * best_call_seconds(
                              lambda: f_before(x, xi, cl.p_value)),
                          "now": 1e6 * best_call_seconds(lambda: fcl_now(x, xi, p))}
    out["rk8_step_us"] = {"before": 1e6 * best_call_seconds(lambda: s_before(x, xi, p, 0.01, w)),
                          "now": 1e6 * best_call_seconds(lambda: s_now(x, xi, p, 0.01, w))}
    a, b = f_before(x, xi, cl.p_value)[0], fcl_now(x, xi, p)[0]
    out["fcl_max_relative_difference"] = float(np.abs(a - b).max() / np.abs(a).max())
    a, b = s_before(x, xi, p, 0.01, w)[0], s_now(x, xi, p, 0.01, w)[0]
    out["rk8_max_relative_difference"] = float(np.abs(a - b).max() / np.abs(a).max())
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", default="2", help="comma-separated phases (default 2)")
    args = parser.parse_args()
    phases = [int(p) for p in args.phases.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["WALKBMI_CACHE"] = tmp  # every compile is a first compile
        rows = [bench_phase(i) for i in phases]
    print(f"{'phase':>5} {'function':>8} {'before s':>9} {'now s':>7}")
    for r in rows:
        for kind in ("fcl", "ctl", "forces", "rk8"):
            now = r["now_s"].get(kind)
            print(f"{r['phase']:>5} {kind:>8} {r['before_s'][kind]:9.1f} "
                  f"{'(in fcl)' if now is None else f'{now:7.1f}'}")
        print(f"{r['phase']:>5} {'total':>8} {r['before_total_s']:9.1f} {r['now_total_s']:7.1f}"
              f"   now/before {r['compile_ratio_now_to_before']:.2f}")
        print(f"      calls: closed loop {r['fcl_call_us']['before']:.1f} -> "
              f"{r['fcl_call_us']['now']:.1f} us, rk8 step {r['rk8_step_us']['before']:.1f} -> "
              f"{r['rk8_step_us']['now']:.1f} us; results differ by "
              f"{r['fcl_max_relative_difference']:.1e} / {r['rk8_max_relative_difference']:.1e}")
    print(json.dumps({"machine": platform.processor() or platform.machine(),
                      "cpus": os.cpu_count(), "rows": rows}))


if __name__ == "__main__":
    main()
