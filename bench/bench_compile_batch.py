"""Benchmark of a closed loop's first compile on all cores: the flows and the controls of the
three phases as one batch of six (now, ``ClosedLoop._TOGETHER``) against two batches of three
(before: the flows when the first flow was needed, then the controls), side by side.

Run with ``python bench/bench_compile_batch.py`` (about 2 minutes on 2 cores). Each variant
compiles the same six C files (the packaged orbit's closed loop) into an empty temporary cache,
the batch "now" first so that any warm-up favours the one before; a batch runs one compiler per
core (:func:`walkbmi.compiled.compile_all`). It reports the wall-clock seconds of each and the
ratio now / before (below 1: now is faster). The last line of stdout is one JSON object.
"""
from __future__ import annotations

import json
import os
import platform
import tempfile
import time


def main() -> dict:
    from walkbmi.compiled import compile_all
    from walkbmi.hybrid import HybridModel
    from walkbmi.model import BipedModel
    from walkbmi.poincare.orbit import default_orbit_path, load_orbit

    cl = load_orbit(default_orbit_path(), HybridModel(BipedModel())).closed_loop

    def functions(kind):
        return [cl._piece_function(kind, j) for j in (1, 2, 3)]

    variants = {"now": [functions("fcl") + functions("ctl")],
                "before": [functions("fcl"), functions("ctl")]}
    seconds = {}
    for name, batches in variants.items():
        with tempfile.TemporaryDirectory() as tmp:
            os.environ["WALKBMI_CACHE"] = tmp  # every compile a first compile
            t0 = time.perf_counter()
            for batch in batches:
                assert all(f.compiled for f in compile_all(batch))
            seconds[name] = time.perf_counter() - t0
        print(f"{name:>6}: {len(batches)} batch(es), {seconds[name]:.1f} s")
    out = {"seconds": seconds, "ratio_now_to_before": seconds["now"] / seconds["before"],
           "cores": os.cpu_count(), "machine": platform.processor() or platform.machine()}
    print(f"ratio now / before: {out['ratio_now_to_before']:.2f}")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
