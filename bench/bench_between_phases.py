"""Benchmark of the margin re-solve with the conditions checked between the collocation points:
in every phase (before) against only in the phases whose forces broke a margin (now,
:func:`walkbmi.gait.generate.resolve_between_checks`), side by side.

Run with ``python bench/bench_between_phases.py`` (about 8 minutes on 2 cores, warm compile
cache). It makes the human-like 0.7 m/s gait's first solve from the packaged 0.8 m/s gait (as the
library's chain does), then re-solves it once each way from that solve's polished orbit, with the
extra margins :func:`walkbmi.gait.generate.resolve_extra_margins` asks, one after the other on
one thread, and reports per variant the IPOPT iterations, the solve's and the solve-and-polish
seconds, the margins the polished re-solve still lacks, and the ratios of the seconds to the
every-phase variant. The last line of stdout is one JSON object with every number.
"""
from __future__ import annotations

import dataclasses
import json
import platform
import time


def first_solve(model, speed=0.7, warm=0.8):
    """The human-like gait's first solve at ``speed``, warm-started from the packaged gait."""
    import walkbmi.gait.generate as gen
    from walkbmi.gait import human_like_options, load_gait, normative_at
    from walkbmi.library import example_paths

    opts = human_like_options(speed, normative_at(speed)["step_length_m"])
    saved = gen.MARGIN_ATTEMPTS
    gen.MARGIN_ATTEMPTS = 1
    try:
        return gen.make_gait(model, opts, log=lambda line: None,
                             guess=load_gait(example_paths(warm, human_like=True)["gait"], model))
    finally:
        gen.MARGIN_ATTEMPTS = saved


def resolve(model, gait, between):
    """One margin re-solve of ``gait`` with ``between`` checks per phase; its figures."""
    import walkbmi.gait.generate as gen
    from walkbmi.gait.guess import guess_from_gait
    from walkbmi.gait.nlp import gait_nlp, release_gait_nlp

    opts = gen.gait_options(gait)
    v = gait.metadata["verification"]
    limits = opts.limits(model)
    lost = gen.margin_shortfall(v, limits)
    extra = gen.resolve_extra_margins(opts, v, lost, between)
    opts = dataclasses.replace(opts, extra_margins=extra, between_checks=between)
    release_gait_nlp()
    t = time.perf_counter()
    nlp = gait_nlp(model, opts, guess=guess_from_gait(gait))
    made = gen._solve_and_polish(model, nlp, opts, None, lambda line: None,
                                 start=gait.metadata["polish"]["leg_intervals"], only_start=True,
                                 max_iter=gen.MARGIN_RESOLVE_MAX_ITER)
    seconds = time.perf_counter() - t
    release_gait_nlp()
    solver = made.metadata["solver"]
    return {"between_checks": list(between), "iterations": solver["iter_count"],
            "ipopt_seconds": solver["ipopt_seconds"], "seconds": seconds,
            "lost": gen.margin_shortfall(made.metadata["verification"], limits)}


def main() -> dict:
    import walkbmi.gait.generate as gen
    from walkbmi.model import BipedModel

    model = BipedModel()
    t = time.perf_counter()
    gait = first_solve(model)
    v, opts = gait.metadata["verification"], gen.gait_options(gait)
    lost = gen.margin_shortfall(v, opts.limits(model))
    now = gen.resolve_between_checks(opts, v, lost)
    result = {"machine": platform.processor() or platform.machine(),
              "first_solve_seconds": time.perf_counter() - t, "first_solve_lost": lost,
              "violation_phases": v.get("violation_phases")}
    result["every_phase"] = resolve(model, gait, (1, 1, 1))
    result["lost_phases"] = resolve(model, gait, now)
    for key in ("ipopt_seconds", "seconds"):
        result[f"{key}_ratio"] = result["lost_phases"][key] / result["every_phase"][key]
    for name in ("every_phase", "lost_phases"):
        r = result[name]
        print(f"{name} {r['between_checks']}: {r['iterations']} iterations, IPOPT "
              f"{r['ipopt_seconds']:.1f} s, with the polish {r['seconds']:.1f} s, lacks "
              f"{r['lost'] or 'nothing'}")
    print(f"ratios (lost phases / every phase): IPOPT {result['ipopt_seconds_ratio']:.2f}, "
          f"with the polish {result['seconds_ratio']:.2f}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
