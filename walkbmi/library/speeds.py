"""The speeds of a gait library: parsing ``--speeds`` and the order of the continuation."""
from __future__ import annotations

import numpy as np


class LibraryError(ValueError):
    """A gait library request that cannot be run, or a folder holding another library.

    Examples
    --------
    >>> from walkbmi.library import LibraryError
    >>> issubclass(LibraryError, ValueError)
    True
    """


def parse_speeds(text) -> tuple:
    """Speeds from ``START:STOP:STEP`` (both ends included) or a comma-separated list (m/s).

    Parameters
    ----------
    text : str or sequence of float
        E.g. ``"0.5:1.4:0.1"`` or ``"0.6,0.8"``.

    Returns
    -------
    tuple of float
        Increasing, rounded to 1e-6 m/s.

    Raises
    ------
    LibraryError
        If the text is malformed, a speed is not finite and positive, the step is not positive,
        or speeds repeat.

    Examples
    --------
    >>> from walkbmi.library import parse_speeds
    >>> parse_speeds("0.5:0.8:0.1")
    (0.5, 0.6, 0.7, 0.8)
    >>> parse_speeds("0.9, 0.7")
    (0.7, 0.9)
    >>> parse_speeds("0.5:1.4")
    Traceback (most recent call last):
    ...
    walkbmi.library.speeds.LibraryError: speeds '0.5:1.4': give START:STOP:STEP (m/s), e.g. 0.5:1.4:0.1, or a list 0.6,0.8
    """
    if isinstance(text, str):
        parts = text.split(":")
        try:
            numbers = [float(p) for p in (parts if len(parts) == 3 else text.split(","))
                       if p.strip()] if len(parts) in (1, 3) else None
        except ValueError:
            numbers = None
        if numbers is None:
            raise LibraryError(f"speeds {text!r}: give START:STOP:STEP (m/s), e.g. 0.5:1.4:0.1, "
                               "or a list 0.6,0.8") from None
        values = numbers
        if len(parts) == 3:
            if len(numbers) != 3:
                raise LibraryError(f"speeds {text!r}: give START:STOP:STEP (m/s)")
            start, stop, step = numbers
            if not (np.isfinite(step) and step > 0):
                raise LibraryError(f"speeds {text!r}: the step must be > 0, got {step}")
            if not stop >= start:
                raise LibraryError(f"speeds {text!r}: STOP {stop} is below START {start}")
            count = int(np.floor((stop - start) / step + 1e-9)) + 1
            values = [start + k * step for k in range(count)]
    else:
        values = [float(v) for v in text]
    if not values:
        raise LibraryError("no speeds given")
    for v in values:
        if not (np.isfinite(v) and v > 0):
            raise LibraryError(f"speed {v} must be finite and > 0 m/s")
    out = tuple(sorted(round(v, 6) for v in values))
    if len(set(out)) != len(out):
        raise LibraryError(f"speeds repeat: {out}")
    return out


def continuation_chains(speeds, anchor: float) -> tuple:
    """The two chains of the continuation: from the speed nearest ``anchor`` up, and down.

    Each gait is warm-started from the one before it in its chain; the first of the up chain
    (the anchor's gait) from the built-in guess, the first of the down chain from the anchor's.

    Parameters
    ----------
    speeds : sequence of float
        Increasing speeds.
    anchor : float
        Where the continuation starts (the default gait's speed).

    Returns
    -------
    (tuple, tuple)
        The up chain (anchor first, increasing) and the down chain (decreasing).

    Examples
    --------
    >>> from walkbmi.library.speeds import continuation_chains
    >>> continuation_chains((0.5, 0.6, 0.7, 0.8, 0.9), 0.8)
    ((0.8, 0.9), (0.7, 0.6, 0.5))
    """
    speeds = tuple(speeds)
    start = int(np.argmin([abs(v - anchor) for v in speeds]))
    return speeds[start:], tuple(reversed(speeds[:start]))


def continuation_plan(speeds, anchor: float) -> list:
    """The continuation as a list of (speed, the speed whose gait warm-starts it), in an order
    where every warm start comes before the gaits it starts (:func:`continuation_chains`).

    Parameters
    ----------
    speeds : sequence of float
        Increasing speeds.
    anchor : float
        Where the continuation starts.

    Returns
    -------
    list of (float, float or None)
        None for the anchor (the built-in guess).

    Examples
    --------
    >>> from walkbmi.library.speeds import continuation_plan
    >>> continuation_plan((0.6, 0.7, 0.8, 0.9), 0.8)
    [(0.8, None), (0.9, 0.8), (0.7, 0.8), (0.6, 0.7)]
    """
    up, down = continuation_chains(speeds, anchor)
    plan = []
    for chain, previous in ((up, None), (down, up[0])):
        for v in chain:
            plan.append((v, previous))
            previous = v
    return plan
