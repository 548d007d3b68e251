"""Benchmark of "one more gait of the library": the chord polish against Newton's, per gait.

Run with ``python bench/bench_gait_polish.py`` (about 4 minutes on 2 cores, warm compile cache).
The library's continuation in one worker (:func:`bench_gait_chain._chain`, the NLP kept): the
human-like gaits of 0.9, 1.0 and 1.1 m/s, each warm-started from the previous one, the first from
the packaged 0.8 m/s gait, made with :func:`walkbmi.gait.make_gait` after a first chain that
builds the NLP (its time is not counted, as for a library's next gait). Then the same chain
twice, side by side: with the polish's Jacobian formed every step (Newton's method, before) and
kept while the residual falls tenfold a step (the chord method, now, :func:`walkbmi.gait.polish.
polish_periodic`). It reports each gait's seconds (the issue's goal: 15 s), its polish's seconds
and Jacobians, the ratio now / before, and how far apart the two chains' gaits are (the exact
orbits' start states). They are not the same to the last digit: the polishes differ by about
1e-7, so what a first solve's polish lost differs by micrometres (0.9 m/s: 5.1121 and 5.1099 mm
of CoP margin), the margin re-solve asks 1.5 times that, and its solution's start moves by 2e-4
with it; the next speeds start from there. The last line of stdout is one JSON object with every
number.
"""
from __future__ import annotations

import functools
from contextlib import contextmanager

from bench_gait_chain import _chain, compare


@contextmanager
def polish_with(chord: bool):
    """make_gait's polish with the chord method on or off."""
    import walkbmi.gait.generate as generate

    original = generate.polish_periodic
    generate.polish_periodic = functools.partial(original, chord=chord)
    try:
        yield
    finally:
        generate.polish_periodic = original


def main() -> dict:
    from walkbmi.model import BipedModel

    model = BipedModel()
    _chain(model, keep=True)  # builds the NLP the two chains below reuse
    runs = {}
    for chord in (False, True):
        with polish_with(chord):
            runs[chord] = _chain(model, keep=True, reuse=True)
    return compare(runs[False], runs[True], labels=("Newton", "chord"),
                   detail=lambda r: (f"polish {r['polish_seconds']:.1f} s, {r['jacobians']} "
                                     f"Jacobians, {r['solves']} solves"))


if __name__ == "__main__":
    main()
