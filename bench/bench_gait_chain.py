"""Benchmark of the library's continuation in one worker: gaits built afresh against the kept NLP.

Run with ``python bench/bench_gait_chain.py`` (about 5 minutes on 2 cores, warm compile cache).
It makes the human-like gaits of a chain of speeds (0.9, 1.0, 1.1 m/s, each warm-started from the
previous one, the first from the packaged 0.8 m/s gait) twice with
:func:`walkbmi.gait.make_gait`: with the kept NLP dropped before every gait (before: every gait
built its NLP, which its own margin re-solves reuse) and kept (now:
:func:`walkbmi.gait.nlp.gait_nlp`, one build for the chain, whose speeds share the collocation
intervals). It reports each gait's
seconds, its solves, and the ratio now / before (below 1: faster), and checks that both runs
made the same gaits (the exact orbits' start states). The last line of stdout is one JSON object
with every number.
"""
from __future__ import annotations

import json
import platform
import time

import numpy as np

CHAIN = (0.9, 1.0, 1.1)
START = 0.8


def _chain(model, keep: bool, reuse: bool = False) -> list:
    """The chain's gaits, the NLP kept from one to the next (``keep``) or built for each;
    ``reuse`` starts with the NLP a previous chain left (else it is built)."""
    from walkbmi.gait import human_like_options, load_gait, make_gait, normative_at
    from walkbmi.gait.nlp import release_gait_nlp
    from walkbmi.library import example_paths

    if not reuse:
        release_gait_nlp()
    previous = load_gait(example_paths(START, human_like=True)["gait"], model)
    rows = []
    for speed in CHAIN:
        if not keep:
            release_gait_nlp()
        opts = human_like_options(speed, normative_at(speed)["step_length_m"])
        t = time.perf_counter()
        gait = make_gait(model, opts, log=lambda _line: None, guess=previous)
        seconds = time.perf_counter() - t
        solver = gait.metadata["solver"]
        rows.append({"speed_mps": speed, "seconds": seconds,
                     "solves": len(gait.metadata["margin_attempts"]),
                     "polish_seconds": gait.metadata["polish"]["seconds"],
                     "jacobians": gait.metadata["polish"]["jacobians"],
                     "last_solve_reused": bool(solver.get("solver_reused")),
                     "x_start": np.asarray(gait.x_start)})
        previous = gait
    return rows


def compare(before: list, now: list, labels=("before", "now"),
            detail=lambda row: f"{row['solves']} solves") -> dict:
    """Each gait's seconds before and now, their ratio and the start states' difference,
    printed a line a gait, and the chain's totals; the last line printed is the JSON result."""
    result = {"machine": platform.processor() or platform.machine(), "gaits": []}
    for b, n in zip(before, now):
        diff = float(np.max(np.abs(b.pop("x_start") - n.pop("x_start"))))
        row = {"speed_mps": b["speed_mps"], "before": b, "now": n,
               "ratio": n["seconds"] / b["seconds"], "start_state_difference": diff}
        result["gaits"].append(row)
        print(f"{b['speed_mps']:.1f} m/s: {labels[0]} {b['seconds']:.1f} s ({detail(b)}), "
              f"{labels[1]} {n['seconds']:.1f} s ({detail(n)}), ratio {row['ratio']:.2f}; "
              f"start states differ by {diff:.1e}", flush=True)
    total_b = sum(r["before"]["seconds"] for r in result["gaits"])
    total_n = sum(r["now"]["seconds"] for r in result["gaits"])
    result.update(before_seconds=total_b, now_seconds=total_n, ratio=total_n / total_b)
    print(f"chain {', '.join(map(str, CHAIN))} m/s: {labels[0]} {total_b:.1f} s, {labels[1]} "
          f"{total_n:.1f} s, ratio {total_n / total_b:.2f}")
    print(json.dumps(result))
    return result


def main() -> dict:
    from walkbmi.model import BipedModel

    model = BipedModel()
    before = _chain(model, keep=False)
    now = _chain(model, keep=True)
    return compare(before, now)


if __name__ == "__main__":
    main()
