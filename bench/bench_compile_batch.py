"""Benchmark of a closed loop's first compile on all cores: one function per phase that returns
the flow, the controller and the contact forces (now, ``ClosedLoop._piece_function``), against
the two per phase before (the flow, and the controller with the forces), each as one parallel
batch, side by side.

Run with ``python bench/bench_compile_batch.py`` (about 2 minutes on 2 cores). Each variant
compiles the packaged orbit's closed loop into an empty temporary cache, "now" first so that
any warm-up favours the one before; a batch runs one compiler per core
(:func:`walkbmi.compiled.compile_all`). It reports the wall-clock seconds of each, the ratio
now / before (below 1: now is faster), the best time of a call of each, and how far the
results differ (0: to the last bit). The last line of stdout is one JSON object.
"""
from __future__ import annotations

import json
import os
import platform
import tempfile
import time

import numpy as np
from bench_compile import best_call_seconds  # one timer (bench/ is on the script's path)


def main() -> dict:
    import casadi as ca

    from walkbmi.compiled import compile_all
    from walkbmi.control import xi0
    from walkbmi.hybrid import HybridModel
    from walkbmi.model import BipedModel
    from walkbmi.poincare.orbit import default_orbit_path, load_orbit

    orbit = load_orbit(default_orbit_path(), HybridModel(BipedModel()))
    cl = orbit.closed_loop

    def before(j):  # the flow, and the controller with the forces: two libraries, no cse
        ins = [cl.x_sx, cl.xi_sx, cl.pieces[j].symbol]
        f, *control = cl._sx_piece[j]
        return [ca.Function(f"before_fcl{j}", ins, [f]),
                ca.Function(f"before_ctl{j}", ins, control)]

    variants = {"now": [cl._piece_function("fcl", j) for j in (1, 2, 3)],
                "before": [fn for j in (1, 2, 3) for fn in before(j)]}
    seconds, compiled = {}, {}
    for name, batch in variants.items():
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["WALKBMI_CACHE"] = tmp  # every compile a first compile
            t0 = time.perf_counter()
            compiled[name] = compile_all(batch)
            seconds[name] = time.perf_counter() - t0
            assert all(f.compiled for f in compiled[name])  # loaded: the files may go
        print(f"{name:>6}: {len(batch)} functions, {seconds[name]:.1f} s")
    # phase 2 at a point off the orbit: now's one call against before's two
    rng = np.random.default_rng(0)
    x, xi = orbit.x_star, xi0() + 0.05 * rng.normal(size=xi0().size)
    p = cl.pieces[2].values_at(x)
    now, (flow, control) = compiled["now"][1], compiled["before"][2:4]
    call_us = {"now": 1e6 * best_call_seconds(lambda: now(x, xi, p)),
               "before": 1e6 * (best_call_seconds(lambda: flow(x, xi, p))
                                + best_call_seconds(lambda: control(x, xi, p)))}
    difference = max(float(np.abs(a - b).max())
                     for a, b in zip(now(x, xi, p), flow(x, xi, p) + control(x, xi, p)))
    out = {"seconds": seconds, "ratio_now_to_before": seconds["now"] / seconds["before"],
           "phase2_call_us": call_us, "max_difference": difference,
           "cores": os.cpu_count(), "machine": platform.processor() or platform.machine()}
    print(f"ratio now / before: {out['ratio_now_to_before']:.2f}; phase 2's flow, controller "
          f"and forces: {call_us['now']:.1f} us in one call, {call_us['before']:.1f} us in two; "
          f"results differ by {difference:.1e}")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
