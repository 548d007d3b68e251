"""Disturbances of the walking cycle: uneven ground (one tile height per step) and pushes.

**Terrain.** Each step's stance foot stands on its own flat tile. Tile 0, under the first
stance foot, is at height 0; the heel strike that ends step ``k`` lands on tile ``k + 1`` at
height ``H[k+1]`` (:attr:`Disturbance.tile_heights` holds ``H[1], H[2], ...``). The simulators
work in the frame of the current stance tile, so the dynamics do not change (they are
invariant to a vertical shift); only these move:

* the swing-heel strike ``3 -> 1`` of step ``k`` is at ``H[k+1] - H[k]``
  (:meth:`Disturbance.heel_strike_height`);
* after that impact the robot is shifted down by the same amount, so that the new stance heel
  is at 0 again (:meth:`Disturbance.shift_after_heel_strike`);
* the swing foot's points may go down to the lowest of the three tiles the swing foot passes
  over (behind, under the stance foot, ahead) before they count as hitting the ground
  (:meth:`Disturbance.swing_ground`). Tile edges are not modelled: a swing foot that would clip
  the riser of a higher tile is not caught (a lenient check, said wherever it is reported).

**Pushes.** A :class:`Push` is an impulse ``P`` (N s) on the torso frame's origin (the midpoint
between the hips) at a phase-local instant. The contacts of the phase hold through it, so the
velocity jump solves the impulsive form of equation (4) (:func:`apply_push`)::

    D (qd+ - qd-) = J_p^T P + J_c^T Lam,   J_c qd+ = 0.

The ground has to deliver ``Lam`` too. An ideal impulse has no duration, so ``Lam`` alone (a
horizontal impulse with no normal part) would always leave the friction cone; a real push lasts
a while, and the weight keeps loading the foot meanwhile. So the push's contact impulse is
checked as the mean contact wrench over the push's duration ``tau`` (:attr:`Push.duration`,
0.1 s by default), ``lam(t-) + Lam / tau``, with the phase's own rule (normal force, friction,
CoP; :func:`push_violations`): a first-order model of a push of length ``tau`` whose state
change is applied at once. The phases before and after the push are checked as any other.

Push directions are in the step's (relabeled) frame: ``forward`` (+y), ``backward`` (-y),
``stance side`` (+x, towards the stance leg's hip: the model's stance leg is its +x leg) and
``swing side`` (-x).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walkbmi.coordinates import IDX, N_Q, TRANSLATION

#: the duration (s) over which a push's contact impulse is averaged for its check
PUSH_DURATION_S = 0.1
#: unit push directions in the step's frame (x towards the stance leg, y forward, z up)
PUSH_DIRECTIONS = {"forward": (0.0, 1.0, 0.0), "backward": (0.0, -1.0, 0.0),
                   "stance side": (1.0, 0.0, 0.0), "swing side": (-1.0, 0.0, 0.0)}


class DisturbanceError(ValueError):
    """A disturbance that cannot be applied (the message names the field).

    Examples
    --------
    >>> from walkbmi.hybrid.disturbance import Push
    >>> try:
    ...     Push(step=0, phase=4, t=0.01, impulse=(0, 1, 0))
    ... except ValueError as exc:
    ...     print(exc)
    push phase must be 1, 2 or 3, got 4
    """


@dataclass(frozen=True)
class Push:
    """An impulsive push on the torso frame's origin.

    Parameters
    ----------
    step : int
        The step it happens in (>= 0).
    phase : int
        The phase (1, 2 or 3).
    t : float
        Phase-local time (s since the phase began, >= 0). A phase that ends earlier gets the
        push at the start of the next phase (:func:`walkbmi.hybrid.cycle.walk`).
    impulse : array_like, shape (3,)
        ``P`` (N s) in the step's frame (x towards the stance leg, y forward, z up).
    duration : float
        ``tau`` (s, > 0): the contact impulse is checked as the mean wrench over this long
        (see the module doc).

    Examples
    --------
    >>> from walkbmi.hybrid.disturbance import Push
    >>> p = Push(step=2, phase=2, t=0.1, impulse=(0.0, -5.0, 0.0))
    >>> p.magnitude, p.direction, p.duration
    (5.0, 'backward', 0.1)
    """

    step: int
    phase: int
    t: float
    impulse: tuple
    duration: float = PUSH_DURATION_S

    def __post_init__(self):
        if int(self.step) != self.step or self.step < 0:
            raise DisturbanceError(f"push step must be an integer >= 0, got {self.step!r}")
        if self.phase not in (1, 2, 3):
            raise DisturbanceError(f"push phase must be 1, 2 or 3, got {self.phase!r}")
        if not (np.isfinite(self.t) and self.t >= 0):
            raise DisturbanceError(f"push time must be finite and >= 0 s, got {self.t!r}")
        p = np.asarray(self.impulse, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise DisturbanceError(f"push impulse must be 3 finite numbers (N s), got "
                                   f"{self.impulse!r}")
        object.__setattr__(self, "impulse", tuple(float(v) for v in p))
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise DisturbanceError(f"push duration must be finite and > 0 s, got "
                                   f"{self.duration!r}")
        object.__setattr__(self, "step", int(self.step))
        object.__setattr__(self, "t", float(self.t))

    @property
    def magnitude(self) -> float:
        """``|P|`` (N s)."""
        return float(np.linalg.norm(self.impulse))

    @property
    def direction(self) -> str:
        """The name of the push's direction (:data:`PUSH_DIRECTIONS`), or ``"other"``."""
        unit = np.asarray(self.impulse) / max(self.magnitude, 1e-300)
        for name, d in PUSH_DIRECTIONS.items():
            if np.allclose(unit, d):
                return name
        return "other"


@dataclass(frozen=True)
class Disturbance:
    """What the world does to a walk besides the flat ground: tile heights and pushes.

    Parameters
    ----------
    tile_heights : sequence of float
        ``H[1], H[2], ...`` (m): the tile the heel strike of step ``k`` lands on is at
        ``H[k+1]``; tile 0 is at 0 and tiles past the list are at the last one's height.
    pushes : sequence of Push
        At most one per (step, phase).

    Examples
    --------
    >>> from walkbmi.hybrid.disturbance import Disturbance
    >>> d = Disturbance(tile_heights=(0.01, -0.01))
    >>> d.heel_strike_height(0), d.heel_strike_height(1), d.heel_strike_height(2)
    (0.01, -0.02, 0.0)
    >>> d.swing_ground(1)                      # tiles 0, 1, 2 at 0, 0.01, -0.01
    -0.02
    >>> Disturbance().is_flat
    True
    """

    tile_heights: tuple = ()
    pushes: tuple = field(default=())

    def __post_init__(self):
        h = np.asarray(self.tile_heights, dtype=float).ravel()
        if not np.all(np.isfinite(h)):
            raise DisturbanceError("tile heights must be finite (m)")
        object.__setattr__(self, "tile_heights", tuple(float(v) for v in h))
        pushes = tuple(self.pushes)
        keys = [(p.step, p.phase) for p in pushes]
        if len(set(keys)) != len(keys):
            raise DisturbanceError("at most one push per (step, phase)")
        object.__setattr__(self, "pushes", pushes)

    @property
    def is_flat(self) -> bool:
        """No tile off 0 and no push: the walk is that of the flat ground."""
        return not self.pushes and not any(self.tile_heights)

    def tile(self, k: int) -> float:
        """Height ``H[k]`` of tile ``k`` (tile 0 at 0; past the list, the last one's).

        Parameters
        ----------
        k : int
            The tile (tile ``k`` is under the stance foot of step ``k``).

        Returns
        -------
        float
            The height (m).

        Examples
        --------
        >>> from walkbmi.hybrid.disturbance import Disturbance
        >>> [Disturbance((0.01, 0.02)).tile(k) for k in range(4)]
        [0.0, 0.01, 0.02, 0.02]
        """
        if k <= 0 or not self.tile_heights:
            return 0.0
        return self.tile_heights[min(k, len(self.tile_heights)) - 1]

    def heel_strike_height(self, step: int) -> float:
        """Height of the heel strike that ends ``step``, above the step's stance tile.

        Parameters
        ----------
        step : int

        Returns
        -------
        float
            ``H[step + 1] - H[step]`` (m): the swing-heel-strike guard's offset.

        Examples
        --------
        >>> from walkbmi.hybrid.disturbance import Disturbance
        >>> Disturbance((0.01, 0.005)).heel_strike_height(1)
        -0.005
        """
        return self.tile(step + 1) - self.tile(step)

    def shift_after_heel_strike(self, step: int, x_plus) -> np.ndarray:
        """The post-impact state of ``step``'s heel strike in the new stance tile's frame.

        Parameters
        ----------
        step : int
        x_plus : array_like, shape (28,)
            The relabeled post-impact state (its stance heel at ``heel_strike_height``).

        Returns
        -------
        numpy.ndarray, shape (28,)
            The same state lowered by ``heel_strike_height(step)``: the stance heel at 0.

        Examples
        --------
        >>> from walkbmi.hybrid.disturbance import Disturbance
        >>> float(Disturbance((0.01,)).shift_after_heel_strike(0, np.ones(28))[2])
        0.99
        """
        x = np.array(x_plus, dtype=float)
        x[IDX["z"]] -= self.heel_strike_height(step)
        return x

    def swing_ground(self, step: int) -> float:
        """Lowest ground under the swing foot of ``step``, in the step's stance frame.

        The lowest of the tiles behind (``k - 1``), under the stance foot (``k``) and ahead
        (``k + 1``): a lenient check that does not model tile edges.

        Parameters
        ----------
        step : int

        Returns
        -------
        float
            The height (m, <= 0).

        Examples
        --------
        >>> from walkbmi.hybrid.disturbance import Disturbance
        >>> Disturbance((0.01, 0.02)).swing_ground(1)       # tiles 0, 0.01, 0.02 m
        -0.01
        """
        k, h0 = step, self.tile(step)
        return min(0.0, self.tile(k - 1) - h0, self.tile(k + 1) - h0)

    def push(self, step: int, phase: int):
        """The push of (``step``, ``phase``), or None.

        Parameters
        ----------
        step, phase : int

        Returns
        -------
        Push or None

        Examples
        --------
        >>> from walkbmi.hybrid.disturbance import Disturbance, Push
        >>> d = Disturbance(pushes=(Push(1, 2, 0.05, (0, 5, 0)),))
        >>> d.push(1, 2).t, d.push(1, 3)
        (0.05, None)
        """
        return next((p for p in self.pushes if (p.step, p.phase) == (step, phase)), None)

    def describe(self) -> str:
        """One line for a table: the tiles' range and the pushes.

        Returns
        -------
        str

        Examples
        --------
        >>> from walkbmi.hybrid.disturbance import Disturbance, Push
        >>> Disturbance((0.01, -0.005), (Push(1, 2, 0.05, (0, 5, 0)),)).describe()
        'tiles -0.005..0.01 m; push 5 N s forward at step 1 phase 2 t = 0.05 s'
        """
        parts = []
        if any(self.tile_heights):
            parts.append(f"tiles {min(self.tile_heights):.4g}..{max(self.tile_heights):.4g} m")
        parts += [f"push {p.magnitude:.4g} N s {p.direction} at step {p.step} phase {p.phase} "
                  f"t = {p.t:.4g} s" for p in self.pushes]
        return "; ".join(parts) or "flat ground"


def fall_offsets(hybrid, phase: int, ground: float) -> np.ndarray:
    """Offsets to subtract from ``hybrid.fall_margins[phase]`` for a swing ground at ``ground``.

    Parameters
    ----------
    hybrid : HybridModel
    phase : int
    ground : float
        The lowest ground (m, <= 0) under the swing foot (:meth:`Disturbance.swing_ground`).

    Returns
    -------
    numpy.ndarray
        ``ground`` on the swing points' margins, 0 elsewhere (the torso's fall height and the
        stance heel are measured from the stance tile).

    Examples
    --------
    >>> from walkbmi.hybrid.disturbance import fall_offsets
    >>> fall_offsets(hybrid, 1, -0.02)
    array([ 0.  , -0.02, -0.02, -0.02])
    """
    names = hybrid.fall_margins[phase].names
    return np.array([ground if n.startswith("swing point") else 0.0 for n in names])


@dataclass
class PushEvent:
    """A push as it happened in a walk.

    Parameters
    ----------
    push : Push
        The push asked for.
    step, phase : int
        Where it was applied (the next phase's start if its own phase ended first).
    t : float
        Global time (s).
    x_minus, x_plus : numpy.ndarray, shape (28,)
        The state before and after.
    contact_impulse : numpy.ndarray
        The phase's contact impulse ``Lam`` (N s).
    mean_wrench : numpy.ndarray or None
        ``lam(t-) + Lam / tau``, the contact forces' mean over the push (checked; None when
        the contact forces at the push were not known).

    Examples
    --------
    >>> from walkbmi.hybrid.disturbance import Push, PushEvent, apply_push
    >>> x_plus, lam = apply_push(hybrid, 1, orbit.x_star, (0.0, 2.0, 0.0))
    >>> ev = PushEvent(Push(0, 1, 0.0, (0.0, 2.0, 0.0)), 0, 1, 0.0, orbit.x_star, x_plus, lam)
    >>> ev.push.direction, ev.contact_impulse.shape
    ('forward', (3,))
    """

    push: Push
    step: int
    phase: int
    t: float
    x_minus: np.ndarray
    x_plus: np.ndarray
    contact_impulse: np.ndarray
    mean_wrench: np.ndarray = None


def apply_push(hybrid, phase: int, x, impulse):
    """The velocity jump of a push ``P`` on the torso frame's origin, the contacts held.

    Parameters
    ----------
    hybrid : HybridModel
    phase : int
        Whose contacts hold (1 heel point, 2 flat foot, 3 toe line).
    x : array_like, shape (28,)
        The state just before.
    impulse : array_like, shape (3,)
        ``P`` (N s) in the step's frame.

    Returns
    -------
    x_plus : numpy.ndarray, shape (28,)
        Same configuration, velocity ``qd+``.
    contact_impulse : numpy.ndarray
        ``Lam``, the impulse the contact rows carry.

    Examples
    --------
    A forward push adds its impulse to the robot's forward momentum; the stance contact takes
    what the held foot does not pass on, so total momentum changes by ``P`` plus ``Lam``'s
    linear part:

    >>> from walkbmi.hybrid.disturbance import apply_push
    >>> x = orbit.x_star
    >>> x_plus, lam = apply_push(hybrid, 1, x, (0.0, 10.0, 0.0))
    >>> J, _ = hybrid.domains[1].jacobian(x_plus[:14])
    >>> bool(np.max(np.abs(J @ x_plus[14:])) < 1e-12), bool(np.array_equal(x_plus[:14], x[:14]))
    (True, True)
    """
    x = np.asarray(x, dtype=float)
    q, qd = x[:N_Q], x[N_Q:]
    D = hybrid.model.mass_matrix(q)
    J, _ = hybrid.domains[phase].jacobian(q)
    k = J.shape[0]
    f = np.zeros(N_Q)
    f[list(TRANSLATION)] = np.asarray(impulse, dtype=float)  # J_p = d(base position)/dq
    kkt = np.block([[D, -J.T], [J, np.zeros((k, k))]])
    rhs = np.concatenate([f, -J @ qd])
    sol = np.linalg.solve(kkt, rhs)
    return np.concatenate([q, qd + sol[:N_Q]]), sol[N_Q:]


def push_violations(hybrid, event: PushEvent, lam_minus, swing_ground: float = 0.0) -> list:
    """The admissibility conditions the push's mean contact wrench breaks.

    Parameters
    ----------
    hybrid : HybridModel
        Its :attr:`~walkbmi.hybrid.HybridModel.limits`.
    event : PushEvent
        The push as applied (its ``mean_wrench`` is set here).
    lam_minus : array_like
        The phase's contact forces of equation (4) just before the push.
    swing_ground : float
        The lowest ground under the swing foot (m).

    Returns
    -------
    list of walkbmi.hybrid.admissibility.Violation
        Quantities named ``push <quantity>`` (empty when the ground can carry the push).

    Examples
    --------
    A sideways push of 1 N s in heel roll is carried; one of 200 N s would lift the heel:

    >>> from walkbmi.hybrid.disturbance import PushEvent, Push, apply_push, push_violations
    >>> x = orbit.x_star
    >>> _, lam = hybrid.domains[1].dynamics(x[:14], x[14:], np.zeros(8))
    >>> def event(p):
    ...     x_plus, big_lam = apply_push(hybrid, 1, x, (p, 0.0, 0.0))
    ...     return PushEvent(Push(0, 1, 0.0, (p, 0.0, 0.0)), 0, 1, 0.0, x, x_plus, big_lam)
    >>> push_violations(hybrid, event(1.0), lam)
    []
    >>> [v.quantity for v in push_violations(hybrid, event(200.0), lam)]
    ['push min_normal_force_N', 'push friction_ratio']
    """
    from walkbmi.hybrid.admissibility import check_segment

    event.mean_wrench = np.asarray(lam_minus, dtype=float) + \
        np.asarray(event.contact_impulse) / event.push.duration
    viol, _ = check_segment(hybrid.model, event.phase, event.step, [event.t], [event.x_plus],
                            [event.mean_wrench], hybrid.limits, swing_ground)
    for v in viol:
        v.quantity = f"push {v.quantity}"
    return viol
