"""How much a gait looks like a person's walk: its kinematics, the targets, and the NLP options
that ask for them.

:func:`gait_kinematics` reads the figures a gait analysis reports off the exact orbit of one
step. The model walks in single support (the swing leg is in the air for the whole step), so one
leg's stride is the stance leg's step followed by the swing leg's step (the gait is left-right
symmetric): joint ranges are taken over both, and the torso's roll, which changes sign from one
step to the next, ranges over twice its largest magnitude.

:class:`HumanTargets` are the human-likeness targets of the gait library (issue 14): swing-knee
flexion, trunk roll range, trunk pitch, and step length near the normative value for the speed
(:mod:`walkbmi.gait.normative`). :func:`human_like_options` turns them into
:class:`walkbmi.gait.GaitOptions` bounds, a little inside the targets, because the polish to an
exact orbit moves the collocation solution.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from walkbmi.coordinates import IDX
from walkbmi.gait.nlp import GaitOptions


def gait_kinematics(gait) -> dict:
    """The gait-analysis figures of one step of a gait (degrees, metres, steps per minute).

    Parameters
    ----------
    gait : walkbmi.gait.Gait
        The gait (its exact-orbit samples).

    Returns
    -------
    dict
        ``peak_swing_knee_deg`` (largest swing-knee flexion), ``stance_knee_deg`` (largest
        stance-knee flexion), ``hip_range_deg``, ``ankle_range_deg`` (sagittal, over a stride),
        ``trunk_roll_range_deg`` (over a stride), ``trunk_pitch_deg`` (the pitch of largest
        magnitude, signed), ``trunk_pitch_range_deg``, ``trunk_yaw_range_deg`` (over a stride),
        ``step_length_m``, ``step_time_s``, ``cadence_steps_per_min``, ``speed_mps``.

    Examples
    --------
    >>> from walkbmi.gait.human import gait_kinematics
    >>> k = gait_kinematics(gait)
    >>> round(k["peak_swing_knee_deg"], 1), round(k["step_length_m"], 2)
    (22.5, 0.4)
    """
    q = np.vstack([gait.phases[i]["q"] for i in (1, 2, 3)])
    deg = np.rad2deg

    def stride_range(name):
        both = np.concatenate([q[:, IDX[f"st_{name}"]], q[:, IDX[f"sw_{name}"]]])
        return float(deg(np.ptp(both)))

    pitch = q[:, IDX["pitch"]]
    T = float(np.sum(gait.durations))
    step = float(gait.metadata.get("step_length_m", np.nan))
    return {"peak_swing_knee_deg": float(deg(-q[:, IDX["sw_knee"]].min())),
            "stance_knee_deg": float(deg(-q[:, IDX["st_knee"]].min())),
            "hip_range_deg": stride_range("hip_pitch"),
            "ankle_range_deg": stride_range("ankle"),
            "trunk_roll_range_deg": float(2 * deg(np.abs(q[:, IDX["roll"]]).max())),
            "trunk_pitch_deg": float(deg(pitch[np.argmax(np.abs(pitch))])),
            "trunk_pitch_range_deg": float(deg(np.ptp(pitch))),
            "trunk_yaw_range_deg": float(2 * deg(np.abs(q[:, IDX["yaw"]]).max())),
            "step_length_m": step, "step_time_s": T,
            "cadence_steps_per_min": 60.0 / T, "speed_mps": step / T}


@dataclass(frozen=True)
class HumanTargets:
    """The human-likeness targets of a gait (degrees; the step-length tolerance as a fraction).

    Parameters
    ----------
    swing_knee_min_deg : float
        Peak swing-knee flexion at least this (a person's is about 60 degrees).
    trunk_roll_range_max_deg : float
        Trunk roll range over a stride at most this.
    trunk_pitch_max_deg : float
        |trunk pitch| at most this throughout.
    step_length_tolerance : float
        Step length within this fraction of the normative value for the speed.
    nlp_reserve_deg : float
        The NLP's bounds lie this far inside the angle targets (the polish to an exact orbit
        moves the angles a little).
    nlp_reserve_fraction : float
        Likewise for the step length's band.

    Examples
    --------
    >>> from walkbmi.gait.human import HumanTargets
    >>> HumanTargets().swing_knee_min_deg
    40.0
    """

    swing_knee_min_deg: float = 40.0
    trunk_roll_range_max_deg: float = 5.0
    trunk_pitch_max_deg: float = 6.0
    step_length_tolerance: float = 0.15
    nlp_reserve_deg: float = 0.2
    nlp_reserve_fraction: float = 0.02

    def check(self, kinematics: dict, normative_step_m: float) -> dict:
        """Which targets a gait meets.

        Parameters
        ----------
        kinematics : dict
            :func:`gait_kinematics` of the gait.
        normative_step_m : float
            The normative step length at the gait's speed.

        Returns
        -------
        dict
            Target name -> bool (``swing_knee``, ``trunk_roll``, ``trunk_pitch``,
            ``step_length``) and ``all``.

        Examples
        --------
        >>> from walkbmi.gait.human import HumanTargets, gait_kinematics
        >>> HumanTargets().check(gait_kinematics(gait), 0.6)["swing_knee"]
        False
        """
        k = kinematics
        met = {"swing_knee": k["peak_swing_knee_deg"] >= self.swing_knee_min_deg,
               "trunk_roll": k["trunk_roll_range_deg"] <= self.trunk_roll_range_max_deg,
               "trunk_pitch": abs(k["trunk_pitch_deg"]) <= self.trunk_pitch_max_deg,
               "step_length": (abs(k["step_length_m"] / normative_step_m - 1)
                               <= self.step_length_tolerance)}
        met = {name: bool(v) for name, v in met.items()}
        met["all"] = all(met.values())
        return met


#: collocation intervals of a human-like gait (phases 1, 2, 3), for steps of up to
#: :data:`HUMAN_LIKE_STEP_TIME_S` and scaled up with longer ones. Its longer phases and faster
#: swing make the default (8, 10, 6) too coarse: at 0.9 m/s the polish to the exact orbit
#: moved the toe-strike impulse's CoP by 3.5 mm, and the re-solves with those margins added
#: lost more (6.3 mm of CoP); with (10, 16, 12) the second solve kept every margin
HUMAN_LIKE_INTERVALS = (10, 16, 12)
#: the toe strike's least normal impulse (N s) in the human-like NLP
#: (:attr:`GaitOptions.toe_strike_impulse`): without it the margin re-solves shrank the impulse
#: (to 0.010 N s at 1.1 m/s) and its CoP moved by millimetres in the polish. Measured at 0.7 m/s
#: from the 0.8 m/s gait: 3 N s ended 1.9 mm short of the impulse's CoP margin after 3 solves,
#: 4 N s kept every margin in 3 (its toes then land at 2.1 m/s, 1.6 m/s without the floor)
HUMAN_LIKE_TOE_STRIKE_IMPULSE_NS = 4.0
#: the step time (s) :data:`HUMAN_LIKE_INTERVALS` were measured on (0.607 m at 0.9 m/s: 0.6749 s)
HUMAN_LIKE_STEP_TIME_S = 0.675


def human_like_options(speed: float, normative_step_m: float,
                       targets: HumanTargets = HumanTargets(),
                       base: GaitOptions | None = None) -> GaitOptions:
    """Gait NLP options that ask for a human-like gait at ``speed``.

    The targets become bounds: the swing knee's flexion mid-swing
    (:attr:`GaitOptions.swing_knee_flexion`), the torso's roll and pitch (its joint limits) and
    the step length's band around the normative value, each :attr:`HumanTargets.nlp_reserve_deg`
    (or ``nlp_reserve_fraction``) inside the target. The phase durations of the initial guess
    scale with the step time, and so do the collocation intervals (:data:`HUMAN_LIKE_INTERVALS`,
    finer than the plain gait's) for steps longer than :data:`HUMAN_LIKE_STEP_TIME_S`. The toe
    strike's normal impulse is at least :data:`HUMAN_LIKE_TOE_STRIKE_IMPULSE_NS` (unless
    ``base`` sets its own), so that the polish keeps its CoP margin.

    Parameters
    ----------
    speed : float
        Walking speed (m/s).
    normative_step_m : float
        Normative step length at that speed (:func:`walkbmi.gait.normative.normative_at`).
    targets : HumanTargets
        The targets.
    base : GaitOptions, optional
        Options to start from (defaults otherwise); their other fields are kept.

    Returns
    -------
    GaitOptions

    Raises
    ------
    ValueError
        If the speed or step length is not finite and positive.

    Examples
    --------
    >>> from walkbmi.gait.human import human_like_options
    >>> opts = human_like_options(0.8, 0.6)
    >>> [round(b, 3) for b in opts.step_length_bounds]
    [0.522, 0.678]
    >>> round(float(np.rad2deg(opts.swing_knee_flexion)), 1), opts.toe_strike_impulse
    (40.2, 4.0)
    """
    for name, value in (("speed", speed), ("normative_step_m", normative_step_m)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be finite and > 0, got {value}")
    base = base or GaitOptions()
    r = np.deg2rad(targets.nlp_reserve_deg)
    roll = np.deg2rad(targets.trunk_roll_range_max_deg) / 2 - r
    pitch = np.deg2rad(targets.trunk_pitch_max_deg) - r
    limits = dict(base.joint_limits, roll=(-roll, roll), pitch=(-pitch, pitch))
    band = targets.step_length_tolerance - targets.nlp_reserve_fraction
    T = normative_step_m / speed
    shares = np.asarray(base.durations_guess) / np.sum(base.durations_guess)
    scale = max(1.0, T / HUMAN_LIKE_STEP_TIME_S)
    intervals = tuple(int(np.ceil(n * scale)) for n in HUMAN_LIKE_INTERVALS)
    return dataclasses.replace(
        base, speed=float(speed), joint_limits=limits, intervals=intervals,
        swing_knee_flexion=float(np.deg2rad(targets.swing_knee_min_deg) + r),
        toe_strike_impulse=base.toe_strike_impulse or HUMAN_LIKE_TOE_STRIKE_IMPULSE_NS,
        step_length_bounds=((1 - band) * normative_step_m, (1 + band) * normative_step_m),
        durations_guess=tuple(float(s) for s in shares * T))
