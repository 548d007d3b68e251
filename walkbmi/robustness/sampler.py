"""The random starts of the basin study: physically valid phase-1 states near the orbit.

Where in the step: the orbit's phase-1 start, just after the swing-heel strike (the start that
:func:`walkbmi.validation.validate` perturbs). Phase 1 (heel roll) pins the stance heel point.

The distribution, for amplitude ``a`` and the sample's own generator
(:func:`sample_rng`):

* **angles**: the 11 non-translational coordinates (torso yaw, roll, pitch and the 8 joints,
  :data:`walkbmi.coordinates.NON_TRANSLATIONAL`) move by ``a d``, with ``d`` uniform on the unit
  sphere of R^11 (a normalized standard normal vector); then the robot is translated so that the
  stance heel is where it was (the contact constraint of phase 1);
* **rates**: the 11 non-translational rates move by ``RATE_FACTOR * a e`` (``e`` uniform on the
  sphere, drawn after ``d``), and the 3 translational rates are solved from ``J_1(q) qd = 0``
  (the stance heel at rest). This is the velocity analogue of the re-placement above: the
  perturbation keeps exactly the requested norm, which an orthogonal projection onto the
  admissible velocities (:func:`walkbmi.hybrid.simulator.project_velocity`) would shrink and
  spread over the translational rates;
* **validity** (rejection sampling): every swing point (heel and toes) at least
  ``-GROUND_TOL`` high (the sole's compliance of :mod:`walkbmi.hybrid.admissibility`, 1 mm;
  the nominal start has one swing toe a few micrometres below the plane), a swing point within
  ``GROUND_TOL``
  of the ground not moving down, and the stance toes not past the toe-strike guard. A ``d``
  that fails is drawn again, then an ``e`` that fails; after ``max_tries`` draws of either,
  :class:`SamplingError`. So the directions are uniform on the part of the sphere that gives a
  valid start.
"""
from __future__ import annotations

import numpy as np

from walkbmi.coordinates import N_Q, NON_TRANSLATIONAL, TRANSLATION
from walkbmi.hybrid.admissibility import GROUND_TOL
from walkbmi.robustness.study import RATE_FACTOR, StudyError

#: the foot points of phase 1 that are not in contact and must stay above the ground
SWING_POINTS = ("sw_h", "sw_rt", "sw_lt")
_FREE = np.array(NON_TRANSLATIONAL)
_TRANS = np.array(TRANSLATION)


class SamplingError(StudyError):
    """No valid start was found in the allowed number of draws (the amplitude is too large).

    Examples
    --------
    >>> from walkbmi.robustness import SamplingError, StudyError
    >>> issubclass(SamplingError, StudyError)
    True
    """


def sample_rng(seed: int, amplitude: float, index: int) -> np.random.Generator:
    """The random generator of one sample: a function of ``(seed, amplitude, index)`` only.

    The amplitude enters by its IEEE-754 bits, so two amplitudes never share directions and a
    sample does not depend on the rest of the ladder, on ``n`` or on the order of the samples.

    Parameters
    ----------
    seed : int
        The study's seed.
    amplitude : float
        The sample's amplitude (rad).
    index : int
        The sample's index within its amplitude.

    Returns
    -------
    numpy.random.Generator
        ``default_rng([seed, bits(amplitude), index])``.

    Examples
    --------
    >>> from walkbmi.robustness import sample_rng
    >>> a = sample_rng(0, 0.01, 3).standard_normal(2)
    >>> bool(np.array_equal(a, sample_rng(0, 0.01, 3).standard_normal(2)))
    True
    >>> bool(np.array_equal(a, sample_rng(0, 0.01, 4).standard_normal(2)))
    False
    """
    bits = int(np.float64(amplitude).view(np.uint64))
    return np.random.default_rng([int(seed), bits, int(index)])


def _direction(rng, size: int) -> np.ndarray:
    v = rng.standard_normal(size)
    return v / np.linalg.norm(v)


def _positions_valid(hybrid, x) -> bool:
    model = hybrid.model
    q = x[:N_Q]
    if min(model.point(p, q)[2] for p in SWING_POINTS) < -GROUND_TOL:
        return False
    guard = hybrid.guards[1]
    return guard.direction * guard.value(x) < 0  # the toe strike is still ahead


def _rates_valid(hybrid, x) -> bool:
    model = hybrid.model
    q, qd = x[:N_Q], x[N_Q:]
    for p in SWING_POINTS:
        if model.point(p, q)[2] <= GROUND_TOL and model.point_jacobian(p, q)[2] @ qd < 0:
            return False
    return True


def admissible_rates(domain, q, qd_free) -> np.ndarray:
    """The velocity with the 11 non-translational rates ``qd_free`` and ``J_i(q) qd = 0``.

    Parameters
    ----------
    domain : walkbmi.hybrid.domains.Domain
        A domain whose contacts the translational rates can hold (phase 1: the heel point).
    q : array_like, shape (14,)
        The configuration.
    qd_free : array_like, shape (11,)
        The rates of :data:`walkbmi.coordinates.NON_TRANSLATIONAL`.

    Returns
    -------
    ndarray, shape (14,)
        The velocity; its translational rates solve ``J_i(q) qd = 0``.

    Examples
    --------
    >>> from walkbmi.robustness.sampler import admissible_rates
    >>> q = orbit.x_star[:14]
    >>> qd = admissible_rates(hybrid.domains[1], q, np.ones(11))
    >>> J, _ = hybrid.domains[1].jacobian(q)
    >>> bool(np.max(np.abs(J @ qd)) < 1e-12), qd[3:].tolist() == [1.0] * 11
    (True, True)
    """
    J, _ = domain.jacobian(np.asarray(q, dtype=float))
    qd = np.zeros(N_Q)
    qd[_FREE] = qd_free
    qd[_TRANS] = np.linalg.solve(J[:, _TRANS], -J[:, _FREE] @ qd[_FREE])
    return qd


def perturbed_start(hybrid, x_start, amplitude: float, rng, max_tries: int = 200) -> np.ndarray:
    """A random valid phase-1 state at angle distance ``amplitude`` from ``x_start``.

    See the module docstring for the distribution and the validity conditions.

    Parameters
    ----------
    hybrid : walkbmi.hybrid.HybridModel
        The hybrid model (its phase-1 domain and toe-strike guard).
    x_start : array_like, shape (28,)
        The orbit's phase-1 start (:func:`walkbmi.validation.orbit_start`).
    amplitude : float
        Norm of the perturbation of the 11 angles (rad); the 11 rates get ``RATE_FACTOR``
        times it (rad/s).
    rng : numpy.random.Generator
        The sample's generator (:func:`sample_rng`).
    max_tries : int
        Most draws of each direction.

    Returns
    -------
    ndarray, shape (28,)
        The start: the stance heel where it was, ``J_1 qd = 0``, swing points above the ground.

    Raises
    ------
    SamplingError
        If no valid direction was drawn in ``max_tries`` tries.

    Examples
    --------
    >>> from walkbmi.robustness import perturbed_start, sample_rng
    >>> from walkbmi.validation import orbit_start
    >>> x0 = orbit_start(orbit)
    >>> x = perturbed_start(hybrid, x0, 0.01, sample_rng(0, 0.01, 0))
    >>> round(float(np.linalg.norm(x[3:14] - x0[3:14])), 12)      # the 11 angles
    0.01
    >>> round(float(np.linalg.norm(x[17:] - x0[17:])), 12)        # the 11 rates
    0.1
    >>> bool(np.allclose(model.point("st_h", x[:14]), model.point("st_h", x0[:14]), atol=1e-12))
    True
    """
    model = hybrid.model
    domain = hybrid.domains[1]
    x_start = np.asarray(x_start, dtype=float)
    q0, qd0 = x_start[:N_Q], x_start[N_Q:]
    heel = model.point("st_h", q0)
    for _ in range(max_tries):
        q = q0.copy()
        q[_FREE] += amplitude * _direction(rng, _FREE.size)
        q[_TRANS] += heel - model.point("st_h", q)  # translate: the heel back in its place
        if _positions_valid(hybrid, np.concatenate([q, qd0])):
            break
    else:
        raise SamplingError(f"amplitude {amplitude} rad: no angle direction in {max_tries} "
                            "draws keeps the swing foot above the ground before toe strike")
    for _ in range(max_tries):
        qd_free = qd0[_FREE] + RATE_FACTOR * amplitude * _direction(rng, _FREE.size)
        x = np.concatenate([q, admissible_rates(domain, q, qd_free)])
        if _rates_valid(hybrid, x):
            return x
    raise SamplingError(f"amplitude {amplitude} rad: no rate direction in {max_tries} draws "
                        "keeps the swing points on the ground from moving into it")


def terrain_disturbance(h: float, steps: int, rng):
    """Uneven ground for a walk of ``steps`` steps: tile heights drawn from U(-h, h).

    Tile 0 (under the first stance foot) is at 0; the heel strike of step ``k`` lands on tile
    ``k + 1`` (:class:`walkbmi.hybrid.disturbance.Disturbance`).

    Parameters
    ----------
    h : float
        Half-width of the heights (m, >= 0; 0 is the flat ground).
    steps : int
        Steps of the walk (one tile each).
    rng : numpy.random.Generator
        The sample's generator (:func:`sample_rng`).

    Returns
    -------
    walkbmi.hybrid.disturbance.Disturbance

    Examples
    --------
    >>> from walkbmi.robustness.sampler import sample_rng, terrain_disturbance
    >>> d = terrain_disturbance(0.02, 5, sample_rng(0, 0.02, 0))
    >>> len(d.tile_heights), bool(max(map(abs, d.tile_heights)) <= 0.02)
    (5, True)
    >>> terrain_disturbance(0.0, 5, sample_rng(0, 0.0, 0)).is_flat
    True
    """
    from walkbmi.hybrid.disturbance import Disturbance

    heights = rng.uniform(-h, h, int(steps)) if h > 0 else np.zeros(int(steps))
    return Disturbance(tile_heights=tuple(heights))


def push_disturbance(magnitude: float, steps: int, durations: dict, rng):
    """One push of ``magnitude`` N s at a random instant of a random step of the first half.

    The step is uniform in ``0 .. max(1, steps // 2) - 1`` (half the walk at least follows
    the push); the phase is drawn with probability proportional to its nominal duration and
    the instant uniformly in its first 90 % (a push the phase's guard outruns is given at the
    next phase's start); the direction is uniform over
    :data:`walkbmi.hybrid.disturbance.PUSH_DIRECTIONS`.

    Parameters
    ----------
    magnitude : float
        ``|P|`` (N s, >= 0; 0 is no push).
    steps : int
        Steps of the walk.
    durations : dict
        Nominal phase durations (s) by phase (the orbit's ``durations``).
    rng : numpy.random.Generator
        The sample's generator (:func:`sample_rng`).

    Returns
    -------
    walkbmi.hybrid.disturbance.Disturbance

    Examples
    --------
    >>> from walkbmi.robustness.sampler import push_disturbance, sample_rng
    >>> d = push_disturbance(5.0, 10, {1: 0.1, 2: 0.3, 3: 0.1}, sample_rng(0, 5.0, 0))
    >>> p = d.pushes[0]
    >>> p.magnitude, p.step < 5, p.t < 0.9 * {1: 0.1, 2: 0.3, 3: 0.1}[p.phase]
    (5.0, True, True)
    """
    from walkbmi.hybrid.disturbance import PUSH_DIRECTIONS, Disturbance, Push

    phases = (1, 2, 3)
    weights = np.array([float(durations[i]) for i in phases])
    step = int(rng.integers(0, max(1, int(steps) // 2)))
    phase = int(rng.choice(phases, p=weights / weights.sum()))
    t = float(rng.uniform(0.0, 0.9 * float(durations[phase])))
    names = sorted(PUSH_DIRECTIONS)
    direction = names[int(rng.integers(0, len(names)))]
    if magnitude <= 0:
        return Disturbance()
    impulse = tuple(magnitude * np.asarray(PUSH_DIRECTIONS[direction]))
    return Disturbance(pushes=(Push(step, phase, t, impulse),))
