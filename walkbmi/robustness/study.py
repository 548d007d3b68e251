"""What a robustness study is: its settings, checked before any work, and its samples.

A study compares controllers (``xi0`` and ``xi*``) on the same random disturbances: ``n``
samples per amplitude of a ladder, each walked ``steps`` steps. Three kinds (:data:`KINDS`),
with the same rows and JSON keys, amplitudes in each kind's own unit:

* ``basin`` (rad): a random start off the orbit (:func:`walkbmi.robustness.perturbed_start`);
  a success completes every step admissibly and converges back to the orbit;
* ``terrain`` (m): from the orbit's start, every heel strike lands on a tile of height drawn
  from U(-h, h) (:func:`walkbmi.robustness.sampler.terrain_disturbance`); a success completes
  every step admissibly (the ground keeps disturbing the walk: no convergence is asked);
* ``push`` (N s): from the orbit's start, one impulsive push of ``|P|`` on the torso at a random
  instant of a random step of the walk's first half, in a random one of four directions
  (:func:`walkbmi.robustness.sampler.push_disturbance`); a success completes every step
  admissibly. A :class:`Sample` is one
(controller, amplitude, index) cell; its random start depends only on ``(seed, amplitude,
index)`` (:func:`walkbmi.robustness.sampler.sample_rng`), so the samples are independent
tasks that can run in any order, alone or on many workers, with the same rows.

:meth:`Study.fingerprint` names everything a row depends on besides its own cell (seed, steps,
the xi* parameters, the orbit, the integrator step, the success rule, the contact model, the
rows' layout): rows written under another fingerprint are never reused.

The contact model (:attr:`Study.bilateral`) is unilateral by default: the first violation of an
admissibility condition ends the walk (an ``inadmissible`` sample). A bilateral study holds the
contacts whatever the ground would have to carry and records the violations, for linear studies
near the orbit; its summary also says which walks converged with the violations ignored.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

#: the amplitude ladder of the basin study (rad)
DEFAULT_AMPLITUDES = (0.0025, 0.005, 0.01, 0.02, 0.04)
#: the rates are perturbed by a direction of norm ``RATE_FACTOR * amplitude`` (rad/s)
RATE_FACTOR = 10.0
#: success: the final section distance at most this fraction of the initial one
CONVERGENCE_RATIO = 0.01
#: what each contact model does with the ground (by ``Study.bilateral``); the study reports it
#: everywhere it reports a success rate (:attr:`Study.contact_model`)
CONTACT_MODELS = {False: "unilateral: the first violation ends the walk",
                  True: "bilateral; violations reported, not enforced"}
#: the version of the rows' columns (part of the fingerprint: rows of an older layout are
#: refused, not mixed)
ROWS_FORMAT = 3
#: the controllers, by the tag used in rows and JSON keys
CONTROLLERS = ("xi_star", "xi0")


@dataclass(frozen=True)
class StudyKind:
    """What one kind of study does to the walk, and in which unit its amplitudes are.

    Parameters
    ----------
    name : str
    unit : str
        The amplitudes' unit.
    amplitudes : tuple of float
        The default ladder.
    amplitude : str
        What an amplitude is.
    converge : bool
        Whether a success must also come back to the orbit (final section distance at most
        ``CONVERGENCE_RATIO`` times the first).
    zero_allowed : bool
        Whether amplitude 0 (the undisturbed walk, a reference cell) is a valid rung.

    Examples
    --------
    >>> from walkbmi.robustness import KINDS
    >>> KINDS["push"].unit, KINDS["terrain"].converge, KINDS["basin"].converge
    ('N s', False, True)
    """

    name: str
    unit: str
    amplitudes: tuple
    amplitude: str
    converge: bool
    zero_allowed: bool


#: the kinds of study (``walkbmi robustness --study``)
KINDS = {
    "basin": StudyKind("basin", "rad", DEFAULT_AMPLITUDES,
                       "norm of the start's perturbation of the 11 angles (rates: "
                       f"{RATE_FACTOR:g} times, rad/s)", True, False),
    "terrain": StudyKind("terrain", "m", (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02),
                         "half-width h of the tiles' heights, U(-h, h)", False, True),
    "push": StudyKind("push", "N s", (0.25, 0.5, 1.0, 2.0, 5.0, 10.0),
                      "impulse |P| of one push on the torso", False, True),
}


class StudyError(ValueError):
    """Settings of a robustness study that cannot be run (the message names the problem).

    Examples
    --------
    >>> from walkbmi.robustness import Study, StudyError
    >>> try:
    ...     Study(n=0)
    ... except StudyError as exc:
    ...     print(exc)
    n (samples per amplitude) must be an integer >= 1, got 0
    """


def parse_amplitudes(value, unit: str = "rad", zero_allowed: bool = False) -> tuple:
    """The amplitude ladder from ``"a1,a2,..."`` or a sequence of numbers, checked.

    Parameters
    ----------
    value : str or sequence of float
        Comma-separated amplitudes, or the numbers themselves.
    unit : str
        Their unit (for the messages).
    zero_allowed : bool
        Accept 0 (the undisturbed reference of the terrain and push studies).

    Returns
    -------
    tuple of float
        The amplitudes, in increasing order.

    Raises
    ------
    StudyError
        If an entry is not a number, not finite or not > 0 (>= 0 with ``zero_allowed``), if
        one repeats, or if there is none.

    Examples
    --------
    >>> from walkbmi.robustness import parse_amplitudes
    >>> parse_amplitudes("0.02, 0.01")
    (0.01, 0.02)
    >>> parse_amplitudes("0.01,-1")
    Traceback (most recent call last):
    ...
    walkbmi.robustness.study.StudyError: amplitude -1.0 must be finite and > 0 (rad)
    """
    items = [s.strip() for s in value.split(",")] if isinstance(value, str) else list(value)
    out = []
    for item in items:
        try:
            a = float(item)
        except (TypeError, ValueError):
            raise StudyError(f"amplitude {item!r} is not a number") from None
        if not math.isfinite(a) or a < 0 or (a == 0 and not zero_allowed):
            raise StudyError(f"amplitude {a!r} must be finite and {'>=' if zero_allowed else '>'}"
                             f" 0 ({unit})")
        out.append(a)
    if not out:
        raise StudyError("no amplitudes given")
    if len(set(out)) != len(out):
        raise StudyError(f"amplitudes repeat: {out}")
    return tuple(sorted(out))


def _whole(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise StudyError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class Sample:
    """One task of a study: walk ``steps`` steps with one controller from one random start.

    Parameters
    ----------
    controller : str
        ``"xi_star"`` or ``"xi0"``.
    amplitude : float
        In the study's unit (:data:`KINDS`): for the basin, the norm of the angle perturbation
        (rad; the rates get ``RATE_FACTOR`` times it, rad/s).
    index : int
        The sample's number within its amplitude (0 .. n-1).
    seed : int
        The study's seed.

    Examples
    --------
    >>> from walkbmi.robustness import Sample
    >>> Sample("xi0", 0.01, 3, seed=0).key
    ('xi0', 0.01, 3)
    """

    controller: str
    amplitude: float
    index: int
    seed: int

    @property
    def key(self) -> tuple:
        """``(controller, amplitude, index)``: what identifies a row within one study."""
        return (self.controller, self.amplitude, self.index)


@dataclass(frozen=True)
class Study:
    """The settings of a basin-of-attraction study, checked when it is made.

    Parameters
    ----------
    n : int
        Samples per amplitude (and controller), >= 1.
    amplitudes : str or sequence of float, optional
        The amplitude ladder in the kind's unit (:func:`parse_amplitudes`); default the kind's.
    seed : int
        Seed of the random starts, >= 0.
    steps : int
        Steps each walk must complete, >= 1.
    h : float
        Step of the compiled rollout's integrator (s; 10 ms, the 8th-order rollout's default).
    bilateral : bool
        Hold the contacts and carry on past violations (recorded, not enforced); by default
        (unilateral) the first violation ends the walk.
    kind : str
        ``"basin"``, ``"terrain"`` or ``"push"`` (:data:`KINDS`).

    Raises
    ------
    StudyError
        For settings that cannot be run (the message names the setting).

    Examples
    --------
    >>> from walkbmi.robustness import Study
    >>> study = Study(n=2, amplitudes="0.01,0.02", steps=3)
    >>> study.amplitudes, len(study.samples())
    ((0.01, 0.02), 8)
    >>> [s.key for s in study.samples()[:3]]
    [('xi_star', 0.01, 0), ('xi0', 0.01, 0), ('xi_star', 0.01, 1)]
    >>> study.contact_model
    'unilateral: the first violation ends the walk'
    >>> Study(kind="terrain").amplitudes, Study(kind="push").unit
    ((0.0005, 0.001, 0.002, 0.005, 0.01, 0.02), 'N s')
    """

    n: int = 32
    amplitudes: tuple = None
    seed: int = 0
    steps: int = 100
    h: float = 1e-2
    bilateral: bool = False
    kind: str = "basin"

    def __post_init__(self):
        if self.kind not in KINDS:
            raise StudyError(f"unknown study {self.kind!r}; the studies are "
                             f"{', '.join(KINDS)}")
        object.__setattr__(self, "n", _whole("n (samples per amplitude)", self.n, 1))
        object.__setattr__(self, "steps", _whole("steps", self.steps, 1))
        object.__setattr__(self, "seed", _whole("seed", self.seed, 0))
        kind = KINDS[self.kind]
        object.__setattr__(self, "amplitudes", parse_amplitudes(
            kind.amplitudes if self.amplitudes is None else self.amplitudes, kind.unit,
            kind.zero_allowed))
        h = float(self.h)
        if not (math.isfinite(h) and 0 < h <= 0.01):
            raise StudyError(f"h (integrator step) must be in (0, 0.01] s, got {self.h!r}")
        object.__setattr__(self, "h", h)
        if not isinstance(self.bilateral, (bool, np.bool_)):
            raise StudyError(f"bilateral must be True or False, got {self.bilateral!r}")
        object.__setattr__(self, "bilateral", bool(self.bilateral))

    @property
    def unit(self) -> str:
        """The amplitudes' unit (``"rad"``, ``"m"``, ``"N s"``)."""
        return KINDS[self.kind].unit

    @property
    def converge(self) -> bool:
        """Whether a success must also come back to the orbit (the basin study)."""
        return KINDS[self.kind].converge

    @property
    def contact(self) -> str:
        """``"unilateral"`` or ``"bilateral"`` (:func:`walkbmi.validation.contact_model`)."""
        from walkbmi.validation import contact_model

        return contact_model(self.bilateral)

    @property
    def contact_model(self) -> str:
        """What the study's contact model does with the ground (:data:`CONTACT_MODELS`)."""
        return CONTACT_MODELS[self.bilateral]

    def samples(self) -> list:
        """Every sample of the study: per amplitude, per index, both controllers.

        Returns
        -------
        list of Sample
            ``2 * n * len(amplitudes)`` samples; the two controllers of one (amplitude, index)
            are adjacent (they share the start: common random numbers).

        Examples
        --------
        >>> from walkbmi.robustness import Study
        >>> len(Study(n=3, amplitudes=(0.01,)).samples())
        6
        """
        return [Sample(c, a, k, self.seed) for a in self.amplitudes for k in range(self.n)
                for c in CONTROLLERS]

    def fingerprint(self, xi_star, orbit_id: str) -> str:
        """A short hash of everything a row depends on besides its (controller, amplitude, index).

        ``n`` and the ladder are not part of it: a sample does not depend on them, so a larger
        study reuses the rows of a smaller one with the same fingerprint.

        Parameters
        ----------
        xi_star : array_like, shape (275,)
            The optimized controller parameters.
        orbit_id : str
            Identifies the orbit (:func:`walkbmi.control.orbit_fingerprint`).

        Returns
        -------
        str
            16 hex digits.

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> from walkbmi.robustness import Study
        >>> a = Study(seed=0).fingerprint(xi0(), "orbit")
        >>> a == Study(seed=0, n=3).fingerprint(xi0(), "orbit"), a == Study(seed=1).fingerprint(
        ...     xi0(), "orbit")
        (True, False)
        >>> a == Study(seed=0, bilateral=True).fingerprint(xi0(), "orbit")
        False
        """
        xi_hash = hashlib.sha256(np.ascontiguousarray(xi_star, dtype=float).tobytes()).hexdigest()
        settings = {"seed": self.seed, "steps": self.steps, "h": self.h, "xi_star": xi_hash,
                    "orbit": orbit_id, "rate_factor": RATE_FACTOR,
                    "convergence_ratio": CONVERGENCE_RATIO, "contact_model": self.contact_model,
                    "rows_format": ROWS_FORMAT, "kind": self.kind}
        return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]
