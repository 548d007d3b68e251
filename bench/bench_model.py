"""Benchmark of the biped model: build time, load time and per-evaluation cost vs Pinocchio.

Run with ``python bench/bench_model.py`` (about 10 s on 2 cores). Measures, side by side in one run:

1. derivation + CSE + code generation from scratch (:func:`walkbmi.model.codegen.generate_source`),
   goal <= 60 s;
2. ``import walkbmi; BipedModel()`` in a fresh interpreter with the committed generated code,
   goal <= 1 s; and, separately, the first ``model.dynamics`` call of a fresh process, which
   compiles the C functions into an empty ``$WALKBMI_CACHE`` (cold) or loads them from it (warm);
3. microseconds per evaluation of ``D(q)`` and ``C(q, qd) qd + G(q)`` at the same 1000 random
   states: ``BipedModel.dynamics`` (compiled C) vs Pinocchio ``crba`` + ``rnea`` on walkbmi's own
   URDF (only the two Pinocchio calls are timed; q is reordered with ``to_pin`` beforehand), and
   CasADi's VM (``BipedModel(compile=False)``) for context.

Each timing is the best of a few repeats (``time.perf_counter``). A table is printed, and the last
line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

N_STATES = 1000
REPEATS = 5
LOAD_CODE = "import walkbmi; from walkbmi.model import BipedModel; BipedModel()"
FIRST_CALL_CODE = """
import time, numpy as np
from walkbmi.model import BipedModel
m = BipedModel()
q, qd = m.random_state(np.random.default_rng(0))
t0 = time.perf_counter()
m.dynamics(q, qd)
print(time.perf_counter() - t0)
"""


def best_of(fn, repeats=REPEATS):
    """Smallest wall time of ``repeats`` calls of ``fn()`` (seconds)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def python_subprocess(code: str, env=None) -> tuple[float, str]:
    """Run ``python -c code``; wall seconds and its stdout."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          check=True)
    return time.perf_counter() - t0, proc.stdout


def bench_generate(params) -> dict:
    from walkbmi.model.codegen import generate_source

    best, info = float("inf"), None
    for _ in range(3):
        t0 = time.perf_counter()
        _, inf = generate_source(params)
        dt = time.perf_counter() - t0
        if dt < best:
            best, info = dt, inf
    return {"generate_seconds": best, "derive_seconds": info["derive_seconds"],
            "cse_seconds": info["cse_seconds"], "n_subexpressions": info["n_subexpressions"]}


def bench_load() -> dict:
    load = min(python_subprocess(LOAD_CODE)[0] for _ in range(REPEATS))
    bare = min(python_subprocess("pass")[0] for _ in range(REPEATS))
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, WALKBMI_CACHE=cache)
        cold = float(python_subprocess(FIRST_CALL_CODE, env)[1].split()[-1])
        warm = float(python_subprocess(FIRST_CALL_CODE, env)[1].split()[-1])
    return {"import_load_seconds": load, "bare_python_seconds": bare,
            "first_call_cold_cache_seconds": cold, "first_call_warm_cache_seconds": warm}


def bench_eval(model) -> dict:
    from walkbmi.model import BipedModel
    from walkbmi.model.crosscheck import PinocchioReference

    rng = np.random.default_rng(0)
    states = [model.random_state(rng) for _ in range(N_STATES)]

    def run_walkbmi(m):
        dyn = m.dynamics
        for q, qd in states:
            dyn(q, qd)

    model.dynamics(*states[0])  # compile / load before timing
    t_c = best_of(lambda: run_walkbmi(model)) / N_STATES

    vm = BipedModel(compile=False)
    vm.dynamics(*states[0])
    t_vm = best_of(lambda: run_walkbmi(vm), repeats=2) / N_STATES

    ref = PinocchioReference(model)
    pin, pm, pd = ref.pin, ref.model, ref.data
    pin_states = [(ref.to_pin(q), ref.to_pin(qd)) for q, qd in states]
    zero = np.zeros(model.n_q)

    def run_pin():
        crba, rnea = pin.crba, pin.rnea
        for qp, vp in pin_states:
            crba(pm, pd, qp)
            rnea(pm, pd, qp, vp, zero)

    run_pin()
    t_pin = best_of(run_pin) / N_STATES

    # the three paths compute the same thing (scaled max error over a subset of the states)
    err = 0.0
    for (q, qd), (qp, vp) in zip(states[:50], pin_states[:50]):
        D, bias = model.dynamics(q, qd)
        M = pin.crba(pm, pd, qp)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.rnea(pm, pd, qp, vp, zero)[ref.perm]
        Dv, bv = vm.dynamics(q, qd)
        scale = max(1.0, np.abs(b).max())
        err = max(err, np.abs(D - ref.from_pin_matrix(M)).max() / max(1.0, np.abs(D).max()),
                  np.abs(bias - b).max() / scale, np.abs(bv - bias).max() / scale,
                  np.abs(Dv - D).max() / max(1.0, np.abs(D).max()))
    return {"walkbmi_compiled_us": t_c * 1e6, "pinocchio_crba_rnea_us": t_pin * 1e6,
            "casadi_vm_us": t_vm * 1e6, "ratio_compiled_over_pinocchio": t_c / t_pin,
            "ratio_vm_over_pinocchio": t_vm / t_pin, "max_scaled_disagreement": err,
            "n_states": N_STATES}


def main() -> dict:
    import casadi
    import pinocchio

    t_start = time.perf_counter()
    from walkbmi.model import BipedModel

    model = BipedModel()
    gen = bench_generate(model.params)
    load = bench_load()
    ev = bench_eval(model)
    res = {**gen, **load, **ev}
    res["total_bench_seconds"] = time.perf_counter() - t_start
    res["env"] = {"python": platform.python_version(), "casadi": casadi.__version__,
                  "pinocchio": pinocchio.__version__, "numpy": np.__version__,
                  "cpu_count": os.cpu_count(), "machine": platform.machine()}

    rows = [
        ("derive + CSE + codegen (generate_source)", f"{gen['generate_seconds']:.2f} s",
         "<= 60 s", f"derive {gen['derive_seconds']:.2f} s, CSE {gen['cse_seconds']:.2f} s, "
                    f"{gen['n_subexpressions']} subexpressions"),
        ("import walkbmi + BipedModel() (subprocess)", f"{load['import_load_seconds']:.2f} s",
         "<= 1 s", f"bare `python -c pass`: {load['bare_python_seconds']:.2f} s"),
        ("first dynamics call, empty cache (compile C)",
         f"{load['first_call_cold_cache_seconds']:.2f} s", "once per machine", ""),
        ("first dynamics call, warm cache (load .so)",
         f"{load['first_call_warm_cache_seconds'] * 1e3:.1f} ms", "", ""),
        ("dynamics: walkbmi compiled C", f"{ev['walkbmi_compiled_us']:.1f} us", "",
         f"{ev['ratio_compiled_over_pinocchio']:.2f}x Pinocchio's time"),
        ("dynamics: Pinocchio crba + rnea", f"{ev['pinocchio_crba_rnea_us']:.1f} us", "",
         "reference"),
        ("dynamics: walkbmi CasADi VM", f"{ev['casadi_vm_us']:.1f} us", "",
         f"{ev['ratio_vm_over_pinocchio']:.1f}x Pinocchio's time"),
    ]
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    head = ("measurement", "result", "goal", "note")
    w = [max(a, len(b)) for a, b in zip(w, head)]
    fmt = "  ".join(f"{{:{'<' if i != 1 else '>'}{n}}}" for i, n in enumerate(w))
    print(f"walkbmi model benchmark ({N_STATES} random states, best of {REPEATS}; "
          f"python {res['env']['python']}, casadi {casadi.__version__}, "
          f"pinocchio {pinocchio.__version__}, {os.cpu_count()} CPUs)")
    print(fmt.format(*head).rstrip())
    print(fmt.format(*("-" * n for n in w)))
    for r in rows:
        print(fmt.format(*r).rstrip())
    print(f"max scaled disagreement of the three dynamics paths: "
          f"{ev['max_scaled_disagreement']:.1e}; benchmark took {res['total_bench_seconds']:.1f} s")
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main()
