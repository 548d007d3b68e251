"""Closed-loop validation (paper Section V, Fig. 2): walk many steps from a perturbed start and
watch the distance to the orbit on the Poincare section.

The run starts at the beginning of a right stance (phase 1, just after the swing-heel strike)
off the orbit, with the perturbation of :class:`Perturbation`:

* a rigid rotation of the whole robot about the stance heel by ``yaw_deg`` (about the vertical),
  ``roll_deg`` and ``pitch_deg`` (about the walking and lateral axes). Phase 1 pins only the heel
  point, so every such rotation satisfies its contact constraints; the signs of roll and pitch are
  chosen so that the swing foot (just lifting off at this instant) goes up, not into the ground;
* ``torso_rate`` rad/s added to the yaw, roll and pitch rates (signs +, -, +) and ``joint_rate``
  rad/s to the eight joint rates (+ on the stance leg, - on the swing leg), then projected onto
  the admissible velocities ``J_1 qdot = 0``.

On every crossing of S_{1->2} the distance ``|sigma(x_k) - sigma(x*)|`` in the 21 section
coordinates is recorded. For an exponentially stable orbit it decays like ``rho(A)^k`` until it
meets the integration error of the rollout (about 1e-8 for the default step).

Contacts are unilateral by default: the first violation of an admissibility condition of
:mod:`walkbmi.hybrid.admissibility` (a contact that would pull, slip or tip, an inadmissible
impact impulse) ends the walk with status ``"inadmissible"`` and the condition, its value and
limit as the reason. ``bilateral=True`` holds the contacts whatever the ground would have to
carry and records the violations instead (for linear studies near the orbit); every result
says which contact model it used (:attr:`ValidationResult.contact`, :func:`contact_model`).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from walkbmi.coordinates import IDX, N_Q
from walkbmi.hybrid.simulator import project_velocity
from walkbmi.io import write_npz
from walkbmi.model.kinematics import rotation
from walkbmi.poincare import section


@dataclass(frozen=True)
class Perturbation:
    """The documented off-orbit start (see the module docstring).

    Parameters
    ----------
    yaw_deg, roll_deg, pitch_deg : float
        Rotation of the whole robot about the stance heel, in degrees.
    torso_rate : float
        Added to the yaw, roll and pitch rates (signs +, -, +), in rad/s.
    joint_rate : float
        Added to the eight joint rates (+ stance leg, - swing leg), in rad/s.

    Examples
    --------
    >>> from walkbmi.validation import Perturbation
    >>> Perturbation()
    Perturbation(yaw_deg=0.06, roll_deg=0.01, pitch_deg=0.02, torso_rate=0.002, joint_rate=0.002)
    """

    # a fifth of the first design's perturbation: under unilateral contact the gait's basin
    # is about 1 mrad (walkbmi robustness), and 2.5 times this start ends the xi* walk in step 1
    yaw_deg: float = 0.06
    roll_deg: float = 0.01
    pitch_deg: float = 0.02
    torso_rate: float = 0.002
    joint_rate: float = 0.002


def contact_model(bilateral: bool) -> str:
    """The name of a walk's contact model, as results and summaries report it.

    Parameters
    ----------
    bilateral : bool
        Whether the contacts were held whatever the ground would have to carry.

    Returns
    -------
    str
        ``"bilateral"`` or ``"unilateral"``.

    Examples
    --------
    >>> from walkbmi.validation import contact_model
    >>> contact_model(False), contact_model(True)
    ('unilateral', 'bilateral')
    """
    return "bilateral" if bilateral else "unilateral"


def euler_zyx(R) -> tuple[float, float, float]:
    """(yaw, roll, pitch) with ``R = Rz(yaw) Ry(roll) Rx(pitch)`` (the torso convention).

    Parameters
    ----------
    R : ndarray, shape (3, 3)
        A rotation matrix.

    Returns
    -------
    tuple of float
        ``(yaw, roll, pitch)`` in rad.

    Examples
    --------
    >>> from walkbmi.model.kinematics import rotation
    >>> from walkbmi.validation import euler_zyx
    >>> R = rotation("z", 0.3) @ rotation("y", 0.2) @ rotation("x", 0.1)
    >>> np.round(euler_zyx(R), 6)
    array([0.3, 0.2, 0.1])
    """
    return (float(np.arctan2(R[1, 0], R[0, 0])), float(np.arcsin(-R[2, 0])),
            float(np.arctan2(R[2, 1], R[2, 2])))


def rotate_about_stance_heel(model, q, R_delta) -> np.ndarray:
    """The configuration with the whole robot rotated by ``R_delta`` about the stance heel.

    Parameters
    ----------
    model : BipedModel
        The model.
    q : array_like, shape (14,)
        A configuration.
    R_delta : ndarray, shape (3, 3)
        The rotation, in world coordinates.

    Returns
    -------
    ndarray, shape (14,)
        The rotated configuration (joint angles unchanged; the stance heel stays where it was).

    Examples
    --------
    >>> from walkbmi.model.kinematics import rotation
    >>> from walkbmi.validation import rotate_about_stance_heel
    >>> q0 = gait.x_start[:14]
    >>> q = rotate_about_stance_heel(model, q0, rotation("z", 0.1))
    >>> bool(np.allclose(model.point("st_h", q), model.point("st_h", q0))), round(q[3] - q0[3], 6)
    (True, 0.1)
    """
    q = np.array(q, dtype=float)
    heel = model.point("st_h", q)
    o, R = model.torso_frame(q)
    o_new = heel + R_delta @ (np.asarray(o) - heel)
    q[[IDX["x"], IDX["y"], IDX["z"]]] = o_new
    q[[IDX["yaw"], IDX["roll"], IDX["pitch"]]] = euler_zyx(R_delta @ R)
    return q


def _swing_height(model, q) -> float:
    return min(model.point(f"sw_{k}", q)[2] for k in ("h", "rt", "lt"))


def perturbed_start(hybrid, x_start, perturbation: Perturbation = Perturbation()) -> np.ndarray:
    """The perturbed phase-1 state from the orbit's phase-1 start ``x_start``.

    Of the four sign choices of roll and pitch the one that lifts the swing foot highest is
    taken; the velocity is projected onto phase 1's admissible velocities.

    Parameters
    ----------
    hybrid : walkbmi.hybrid.HybridModel
        The hybrid model (its phase-1 domain).
    x_start : ndarray, shape (28,)
        The orbit's state at the start of phase 1.
    perturbation : Perturbation
        The perturbation.

    Returns
    -------
    ndarray, shape (28,)
        The perturbed state.

    Examples
    --------
    >>> from walkbmi.validation import perturbed_start
    >>> x = perturbed_start(hybrid, gait.x_start)
    >>> np.degrees(x[3:6] - gait.x_start[3:6]).round(3)    # yaw, roll, pitch
    array([ 0.06,  0.01, -0.02])
    """
    model = hybrid.model
    p = perturbation
    q0, qd0 = np.asarray(x_start[:N_Q]), np.asarray(x_start[N_Q:])
    best = None
    for s_roll in (1, -1):
        for s_pitch in (1, -1):
            R = (rotation("z", np.radians(p.yaw_deg)) @ rotation("y", s_roll *
                 np.radians(p.roll_deg)) @ rotation("x", s_pitch * np.radians(p.pitch_deg)))
            q = rotate_about_stance_heel(model, q0, R)
            if best is None or _swing_height(model, q) > _swing_height(model, best):
                best = q
    qd = qd0.copy()
    qd[[IDX["yaw"], IDX["roll"], IDX["pitch"]]] += p.torso_rate * np.array([1.0, -1.0, 1.0])
    for name in ("hip_roll", "hip_pitch", "knee", "ankle"):
        qd[IDX[f"st_{name}"]] += p.joint_rate
        qd[IDX[f"sw_{name}"]] -= p.joint_rate
    qd = project_velocity(hybrid.domains[1], best, qd)
    return np.concatenate([best, qd])


@dataclass
class ValidationResult:
    """A closed-loop run: status, section distances per step, and the admissibility report.

    Parameters
    ----------
    status : str
        The rollout's status: ``"completed"``, ``"fell"``, ``"missed guard"`` or (unilateral
        contacts) ``"inadmissible"``.
    reason : str
        Why the run ended early (empty otherwise): for ``"inadmissible"`` the first violated
        condition, its value, limit and time.
    steps : int
        Steps completed.
    distances : list of float
        ``|sigma(x_k) - sigma(x*)|`` at every crossing of S_{1->2}.
    rate : float or None
        :func:`decay_rate` of the distances.
    final_distance : float or None
        The last distance.
    admissible : bool
        Whether no admissibility condition was violated.
    violations : list of walkbmi.hybrid.admissibility.Violation
        The violations: with unilateral contacts those of the phase visit or impact that
        ended the run; with bilateral contacts every one of the walk.
    extremes : dict
        Worst value of each admissibility quantity.
    seconds : float
        Time of the rollout.
    perturbation : dict
        The :class:`Perturbation` as a dict.
    contact : str
        The contact model of the walk (:func:`contact_model`): ``"unilateral"`` or
        ``"bilateral"``.
    trajectory : walkbmi.hybrid.simulator.Trajectory, optional
        The walk.

    Examples
    --------
    >>> from walkbmi.control import default_xi_path, load_xi
    >>> from walkbmi.validation import validate
    >>> result = validate(orbit, load_xi(default_xi_path(), orbit), n_steps=1, bilateral=True)
    >>> result.contact, result.status, result.steps, round(result.distances[0], 4)
    ('bilateral', 'completed', 1, 0.0143)
    """

    status: str
    reason: str
    steps: int
    distances: list
    rate: float | None
    final_distance: float | None
    admissible: bool
    violations: list
    extremes: dict
    seconds: float
    perturbation: dict
    contact: str = "unilateral"
    trajectory: object = field(repr=False, default=None)

    def summary(self, suffix: str = "") -> dict:
        """The figures as a flat dict, each key with ``suffix`` appended.

        Parameters
        ----------
        suffix : str
            Appended to every key (e.g. ``"_xi0"`` for the comparison run).

        Returns
        -------
        dict
            ``status``, ``reason``, ``steps``, ``rate``, ``final_distance``, ``admissible``,
            ``extremes``, ``seconds``, ``distances``, ``contact``, the first ten
            ``violations`` as text and the ``violating_steps``.

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> from walkbmi.validation import validate
        >>> summary = validate(orbit, xi0(), n_steps=1, bilateral=True).summary("_xi0")
        >>> summary["contact_xi0"], summary["steps_xi0"], summary["violating_steps_xi0"]
        ('bilateral', 1, [])
        """
        keys = ("status", "reason", "steps", "rate", "final_distance", "admissible", "extremes",
                "seconds", "distances", "contact")
        out = {k + suffix: getattr(self, k) for k in keys}
        out["violations" + suffix] = [str(v) for v in self.violations[:10]]
        out["violating_steps" + suffix] = sorted({v.step for v in self.violations})
        return out


def decay_rate(distances, floor: float = 1e-7) -> float | None:
    """Geometric decay rate per step of the section distances.

    The least-squares slope of ``log d_k`` over the steps before the distance reaches
    ``floor`` (the integration error), skipping the first 3 (transient).

    Parameters
    ----------
    distances : array_like
        Section distances per step.
    floor : float
        Distances at or below it are not used.

    Returns
    -------
    float or None
        ``exp(slope)``; None with fewer than 3 usable distances.

    Examples
    --------
    >>> from walkbmi.validation import decay_rate
    >>> round(decay_rate([0.5 ** k for k in range(10)]), 12), decay_rate([1.0, 0.5])
    (0.5, None)
    """
    d = np.asarray(distances, dtype=float)
    k = np.arange(len(d))
    keep = (k >= 3) & (d > floor) & np.isfinite(d)
    if keep.sum() < 3:
        return None
    slope = np.polyfit(k[keep], np.log(d[keep]), 1)[0]
    return float(np.exp(slope))


def orbit_start(orbit, xi=None) -> np.ndarray:
    """The orbit's phase-1 start: the state just after the swing-heel strike.

    One step of the Poincare map from ``orbit.x_star`` with ``xi`` (default ``xi0``; on the
    invariant orbit the controller does not depend on xi, so the start is the same for every
    controller up to the integration error).

    Parameters
    ----------
    orbit : walkbmi.poincare.Orbit
        The orbit.
    xi : ndarray, shape (275,), optional
        The controller parameters of the step (default ``xi0``).

    Returns
    -------
    ndarray, shape (28,)
        The phase-1 start.

    Examples
    --------
    >>> from walkbmi.validation import orbit_start
    >>> x = orbit_start(orbit)
    >>> hybrid.domains[1].check_state(x)                # on phase 1's manifold: no error
    >>> bool(abs(model.point("st_h", x[:14])[2]) < 1e-12)         # the heel on the ground
    True
    """
    from walkbmi.control.params import xi0
    from walkbmi.poincare.map import poincare_map

    _, rec = poincare_map(orbit.closed_loop, orbit.x_star, xi0() if xi is None else xi,
                          record=True)
    return np.array(rec["start"][1], dtype=float)


def walk_from(orbit, rollout, x0, xi, n_steps: int, progress: bool = False,
              bilateral: bool = False, disturbance=None):
    """Walk ``n_steps`` steps from the phase-1 state ``x0`` and record, on every crossing of
    S_{1->2}, the distance ``|sigma(x_k) - sigma(x*)|`` in the 21 section coordinates.

    The crossing of step ``k`` is recorded before its toe-strike impact is checked, so a
    unilateral walk that an inadmissible impact ends there still has its distance ``d_k``.

    Parameters
    ----------
    orbit : walkbmi.poincare.Orbit
        The orbit (its fixed point ``x_star``).
    rollout : walkbmi.control.Rollout
        The compiled closed-loop rollout.
    x0 : ndarray, shape (28,)
        A phase-1 state.
    xi : ndarray, shape (275,)
        Controller parameters.
    n_steps : int
        Steps to walk.
    progress : bool
        Show a progress bar.
    bilateral : bool
        Hold the contacts whatever the ground would have to carry and record the violations;
        by default (unilateral) the first violation ends the walk as ``"inadmissible"``.
    disturbance : walkbmi.hybrid.disturbance.Disturbance, optional
        Uneven ground and pushes (:func:`walkbmi.hybrid.cycle.walk`).

    Returns
    -------
    trajectory : walkbmi.hybrid.Trajectory
        The walk.
    distances : list of float
        The section distance at each toe strike.

    Examples
    --------
    >>> from walkbmi.control import Rollout, xi0
    >>> from walkbmi.validation import orbit_start, walk_from
    >>> traj, d = walk_from(orbit, Rollout(orbit.closed_loop), orbit_start(orbit), xi0(), 1,
    ...                     bilateral=True)
    >>> traj.status, d[0] < 1e-6
    ('completed', True)
    """
    z_star = section.to_coordinates(orbit.x_star)
    distances = []
    traj = rollout.simulate(x0, xi, n_steps, start_phase=1, progress=progress,
                            bilateral=bilateral, disturbance=disturbance,
                            on_section=lambda _k, x: distances.append(
                                float(np.linalg.norm(section.to_coordinates(x) - z_star))))
    return traj, distances


def validate(orbit, xi, n_steps: int = 100, perturbation: Perturbation = Perturbation(),
             h: float | None = None, progress: bool = False, rollout=None,
             bilateral: bool = False) -> ValidationResult:
    """Walk ``n_steps`` steps under ``Gamma(., xi)`` from :func:`perturbed_start`.

    A fall is a result (``status == "fell"`` with the reason and step), not an exception; so
    is, with unilateral contacts (the default), the first violated admissibility condition
    (``status == "inadmissible"``, the condition, value and limit in ``reason``).

    Parameters
    ----------
    orbit : walkbmi.poincare.Orbit
        The orbit (its closed loop and fixed point).
    xi : ndarray, shape (275,)
        Controller parameters.
    n_steps : int
        Steps to walk.
    perturbation : Perturbation
        The off-orbit start.
    h : float, optional
        Step of the rollout's integrator, in s (when ``rollout`` is not given; default the
        rollout's own, :class:`walkbmi.control.rollout.Rollout`).
    progress : bool
        Show a progress bar.
    rollout : walkbmi.control.rollout.Rollout, optional
        A rollout of ``orbit.closed_loop`` to reuse (its compiled functions).
    bilateral : bool
        Hold the contacts and carry on past violations (recorded); by default the first
        violation ends the walk (unilateral contacts).

    Returns
    -------
    ValidationResult
        Status, distances, decay rate, the admissibility report and the contact model.

    Examples
    --------
    >>> from walkbmi.control import default_xi_path, load_xi
    >>> from walkbmi.validation import validate
    >>> result = validate(orbit, load_xi(default_xi_path(), orbit), n_steps=1, bilateral=True)
    >>> result.status, round(result.distances[0], 4), result.contact
    ('completed', 0.0143, 'bilateral')

    The paper's 100 steps (``walkbmi simulate``; about a minute):

    >>> result = validate(orbit, load_xi(default_xi_path(), orbit))    # doctest: +SKIP
    """
    from walkbmi.control.rollout import Rollout

    cl = orbit.closed_loop
    rollout = rollout or Rollout(cl, h=h)
    x0 = perturbed_start(cl.hybrid, orbit_start(orbit, xi), perturbation)
    t0 = time.perf_counter()
    traj, distances = walk_from(orbit, rollout, x0, xi, n_steps, progress=progress,
                                bilateral=bilateral)
    seconds = time.perf_counter() - t0
    return ValidationResult(
        status=traj.status, reason=traj.reason, steps=traj.steps_completed,
        distances=distances, rate=decay_rate(distances),
        final_distance=distances[-1] if distances else None, admissible=traj.admissible,
        violations=traj.violations, extremes=traj.extremes, seconds=seconds,
        perturbation=asdict(perturbation), contact=contact_model(bilateral), trajectory=traj)


def save_trajectory(path, trajectory) -> None:
    """Write the segments (phase, step, t, x), events, status and violations of a walk, for the
    replay.

    A unilateral walk that a violation ended keeps its cut last segment, its status
    ``"inadmissible"``, the reason and the violations, so the loaded walk is as inadmissible
    as the one saved.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file (written atomically).
    trajectory : walkbmi.hybrid.simulator.Trajectory
        The walk (inputs and forces are not kept).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.validation import load_trajectory, save_trajectory
    >>> traj = hybrid.simulate(gait.x_start, gait.open_loop_controller(), n_steps=1)
    >>> path = Path(tempfile.mkdtemp()) / "walk.npz"
    >>> save_trajectory(path, traj)
    >>> again = load_trajectory(path)
    >>> len(again.segments) == len(traj.segments), again.status == traj.status
    (True, True)
    >>> again.violations == traj.violations
    True
    """
    arrays = {}
    for k, seg in enumerate(trajectory.segments):
        arrays[f"t{k}"], arrays[f"x{k}"] = seg.t, seg.x
    meta = np.array([[seg.phase, seg.step] for seg in trajectory.segments], dtype=int)
    ev = trajectory.events
    viol = trajectory.violations
    write_npz(
        path, compressed=True, segments=meta.reshape(-1, 2), status=np.array(trajectory.status),
        reason=np.array(trajectory.reason), steps=trajectory.steps_completed,
        events=np.array([[e.source, e.target, e.step, e.t] for e in ev]).reshape(-1, 4),
        x_minus=np.array([e.x_minus for e in ev]).reshape(-1, 2 * N_Q),
        x_plus=np.array([e.x_plus for e in ev]).reshape(-1, 2 * N_Q),
        violation_values=np.array([[v.t, v.phase, v.step, v.value, v.limit, v.t_first]
                                   for v in viol], dtype=float).reshape(-1, 6),
        violation_quantities=np.array([v.quantity for v in viol], dtype=str), **arrays)


def load_trajectory(path):
    """Inverse of :func:`save_trajectory` (inputs and forces are not kept).

    Parameters
    ----------
    path : str or Path
        A file written by :func:`save_trajectory`.

    Returns
    -------
    walkbmi.hybrid.simulator.Trajectory
        Segments (without inputs and forces), events, status, reason, steps and violations
        (none from a file written before they were saved).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.validation import load_trajectory, save_trajectory
    >>> traj = hybrid.simulate(gait.x_start, gait.open_loop_controller(), n_steps=1)
    >>> path = Path(tempfile.mkdtemp()) / "walk.npz"
    >>> save_trajectory(path, traj)
    >>> bool(np.array_equal(load_trajectory(path).segments[0].x, traj.segments[0].x))
    True
    """
    from walkbmi.hybrid.admissibility import Violation
    from walkbmi.hybrid.simulator import Event, Segment, Trajectory

    with np.load(path, allow_pickle=False) as z:
        traj = Trajectory(status=str(z["status"]), reason=str(z["reason"]),
                          steps_completed=int(z["steps"]))
        for k, (phase, step) in enumerate(z["segments"]):
            traj.segments.append(Segment(int(phase), int(step), z[f"t{k}"], z[f"x{k}"],
                                         None, None))
        for (src, tgt, step, t), xm, xp in zip(z["events"], z["x_minus"], z["x_plus"]):
            traj.events.append(Event("", int(src), int(tgt), float(t), int(step), xm, xp))
        if "violation_values" in z:
            for (t, phase, step, value, limit, t_first), quantity in zip(
                    z["violation_values"], z["violation_quantities"]):
                traj.violations.append(Violation(float(t), int(phase), int(step), str(quantity),
                                                 float(value), float(limit), float(t_first)))
    return traj
