"""A hand-tuned demo walker: one heel-strike pose and a smooth joint-space feedback that walks.

This is *not* the paper's controller (that is the virtual-constraint family of Section III,
tuned by the BMI of Section IV). It exists so the hybrid model can be exercised end to end
before a gait is optimized: the notebooks, tests and benchmarks need a closed loop that goes
through all three domains and both impacts.

>>> from walkbmi.model import BipedModel
>>> from walkbmi.hybrid.demo import demo_walk_start
>>> hybrid, x0, controller = demo_walk_start(BipedModel())
>>> traj = hybrid.simulate(x0, controller, n_steps=1)
>>> traj.status, [e.kind for e in traj.events]
('completed', ['toe strike', 'heel lift', 'swing-heel strike'])

The feedback (:class:`DemoController`) is SIMBICON-like (Yin, Loken, van de Panne, SIGGRAPH
2007), a smooth function of the state and the phase index only:

* torso pitch and roll, unactuated, are regulated through the stance hip: the stance hip torque
  is minus the desired torso torque minus the swing hip torque (the hips are the only joints that
  act on the torso);
* the swing thigh tracks a world-frame angle that moves forward with the phasing variable
  ``s = y_hip - y_stance_heel`` and is corrected by the forward and lateral velocity (foot
  placement feedback); the swing knee flexes early in the step for clearance and extends
  before the strike; the swing foot is held toes-up in the world so the heel lands first;
* the stance knee is held slightly flexed; the stance ankle is weak in the heel-roll phase (the
  foot slaps flat), holds little torque in the flat-foot phase and pushes off (plantar flexion)
  in the toe-roll phase.

Angles follow :mod:`walkbmi.coordinates`: positive pitch-type joint angles swing the distal
segment forward (+y), knee flexion is negative, and the world pitch of a foot is approximately
``pitch + hip_pitch + knee + ankle`` (positive = toes up).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walkbmi.coordinates import IDX, N_Q, N_U
from walkbmi.hybrid import guards as G
from walkbmi.hybrid.simulator import HybridModel, place_on_ground

_YAW, _ROLL, _PITCH = IDX["yaw"], IDX["roll"], IDX["pitch"]
_ST = {j: IDX[f"st_{j}"] for j in ("hip_roll", "hip_pitch", "knee", "ankle")}
_SW = {j: IDX[f"sw_{j}"] for j in ("hip_roll", "hip_pitch", "knee", "ankle")}
_U = {name: IDX[name] - (N_Q - N_U) for name in
      [f"{leg}_{j}" for leg in ("st", "sw") for j in ("hip_roll", "hip_pitch", "knee", "ankle")]}


def _smoothstep(s, s0, s1):
    """C1 ramp from 0 (s <= s0) to 1 (s >= s1)."""
    r = np.clip((s - s0) / (s1 - s0), 0.0, 1.0)
    return r * r * (3.0 - 2.0 * r)


@dataclass
class DemoController:
    """Smooth state feedback ``u = controller(phase, t, x)`` for :func:`demo_walk_start`.

    Every attribute is a gain (N m/rad, N m s/rad) or a reference (rad, m). Time ``t`` is not
    used: the law depends on the phase index and the state only.
    """

    model: object = field(repr=False)
    # torso (through the stance hip)
    torso_pitch_ref: float = -0.05
    kp_torso: float = 900.0
    kd_torso: float = 120.0
    kp_torso_roll: float = 900.0
    kd_torso_roll: float = 120.0
    roll_feedforward: bool = True
    # swing leg (world thigh angle, knee, world foot pitch)
    swing_thigh_start: float = -0.30
    swing_thigh_peak: float = 0.45
    swing_thigh_end: float = 0.30
    swing_s0: float = -0.25
    swing_s1: float = 0.05
    retract_s0: float = 0.12
    retract_s1: float = 0.25
    swing_velocity_gain: float = 0.0
    swing_velocity_ref: float = 0.8
    kp_swing_hip: float = 400.0
    kd_swing_hip: float = 40.0
    swing_knee_flexed: float = -1.0
    swing_knee_extended: float = -0.05
    swing_knee_s0: float = -0.05
    swing_knee_s1: float = 0.20
    kp_swing_knee: float = 200.0
    kd_swing_knee: float = 15.0
    swing_foot_pitch_mid: float = 0.0
    swing_foot_pitch: float = 0.25
    swing_foot_s0: float = 0.15
    swing_foot_s1: float = 0.30
    kp_swing_ankle: float = 30.0
    kd_swing_ankle: float = 2.0
    swing_roll_ref: float = -0.05
    swing_roll_velocity_gain: float = 0.0
    kp_swing_roll: float = 400.0
    kd_swing_roll: float = 40.0
    # stance leg
    stance_knee_ref: float = -0.08
    kp_stance_knee: float = 800.0
    kd_stance_knee: float = 60.0
    landing_foot_pitch: float = -0.05
    kp_ankle_heel_roll: float = 0.0
    kd_ankle_heel_roll: float = 2.0
    kd_ankle_flat: float = 5.0
    push_torque: float = 120.0
    push_s0: float = 0.02
    push_s1: float = 0.12
    kd_ankle_push: float = 5.0

    def __post_init__(self):
        p = self.model.params
        upper = p["m_torso"] + p["m_thigh"] + p["m_shank"] + p["m_foot"]
        self._roll_gravity = upper * p["g"] * p["hip_half_width"]

    def phasing(self, x) -> float:
        """``s = y_hip - y_stance_heel`` (m): how far the hips are ahead of the stance heel."""
        return G.hip_ahead_of_heel(self.model, x)

    def __call__(self, phase: int, t: float, x) -> np.ndarray:
        q, qd = x[:N_Q], x[N_Q:]
        s = self.phasing(x)
        u = np.zeros(N_U)

        # swing hip pitch: world thigh angle (pitch + hip pitch) moving forward with s
        vy = qd[IDX["y"]]
        a = _smoothstep(s, self.swing_s0, self.swing_s1)
        r = _smoothstep(s, self.retract_s0, self.retract_s1)
        thigh_ref = (1 - a) * self.swing_thigh_start + a * self.swing_thigh_peak \
            + r * (self.swing_thigh_end - self.swing_thigh_peak) \
            + self.swing_velocity_gain * (vy - self.swing_velocity_ref)
        thigh = q[_PITCH] + q[_SW["hip_pitch"]]
        thigh_d = qd[_PITCH] + qd[_SW["hip_pitch"]]
        u[_U["sw_hip_pitch"]] = -self.kp_swing_hip * (thigh - thigh_ref) \
            - self.kd_swing_hip * thigh_d
        # swing hip roll: world leg roll (roll + hip roll), lateral velocity feedback
        vx = qd[IDX["x"]]
        roll_ref = self.swing_roll_ref + self.swing_roll_velocity_gain * vx
        leg_roll = q[_ROLL] + q[_SW["hip_roll"]]
        leg_roll_d = qd[_ROLL] + qd[_SW["hip_roll"]]
        u[_U["sw_hip_roll"]] = -self.kp_swing_roll * (leg_roll - roll_ref) \
            - self.kd_swing_roll * leg_roll_d
        # swing knee: flexed early, extended before the strike
        b = _smoothstep(s, self.swing_knee_s0, self.swing_knee_s1)
        knee_ref = (1 - b) * self.swing_knee_flexed + b * self.swing_knee_extended
        u[_U["sw_knee"]] = -self.kp_swing_knee * (q[_SW["knee"]] - knee_ref) \
            - self.kd_swing_knee * qd[_SW["knee"]]
        # swing ankle: world foot pitch toes-up
        sw = [_PITCH, _SW["hip_pitch"], _SW["knee"], _SW["ankle"]]
        foot = q[sw].sum()
        foot_d = qd[sw].sum()
        c = _smoothstep(s, self.swing_foot_s0, self.swing_foot_s1)
        foot_ref = (1 - c) * self.swing_foot_pitch_mid + c * self.swing_foot_pitch
        u[_U["sw_ankle"]] = -self.kp_swing_ankle * (foot - foot_ref) \
            - self.kd_swing_ankle * foot_d

        # torso through the stance hip: torque on the torso = -(u_st_hip + u_sw_hip)
        tau_pitch = -self.kp_torso * (q[_PITCH] - self.torso_pitch_ref) \
            - self.kd_torso * qd[_PITCH]
        tau_roll = -self.kp_torso_roll * q[_ROLL] - self.kd_torso_roll * qd[_ROLL]
        u[_U["st_hip_pitch"]] = -tau_pitch - u[_U["sw_hip_pitch"]]
        if self.roll_feedforward:  # the stance hip carries torso + swing leg at hip_half_width
            tau_roll += self._roll_gravity
        u[_U["st_hip_roll"]] = -tau_roll - u[_U["sw_hip_roll"]]

        # stance knee and ankle
        u[_U["st_knee"]] = -self.kp_stance_knee * (q[_ST["knee"]] - self.stance_knee_ref) \
            - self.kd_stance_knee * qd[_ST["knee"]]
        qa, qda = q[_ST["ankle"]], qd[_ST["ankle"]]
        if phase == 1:  # world foot pitch lowered softly toward the ground
            st = [_PITCH, _ST["hip_pitch"], _ST["knee"], _ST["ankle"]]
            u[_U["st_ankle"]] = -self.kp_ankle_heel_roll * (q[st].sum() - self.landing_foot_pitch) \
                - self.kd_ankle_heel_roll * qd[st].sum()
        else:  # plantar flexion (push-off) torque growing with s, continuous at heel lift
            push = self.push_torque * _smoothstep(s, self.push_s0, self.push_s1)
            kd = self.kd_ankle_flat if phase == 2 else self.kd_ankle_push
            u[_U["st_ankle"]] = -push - kd * qda
        return u


@dataclass
class DemoPose:
    """Heel-strike pose and velocity of :func:`demo_walk_start` (rad, rad/s, m/s)."""

    torso_pitch: float = -0.05
    stance_thigh: float = 0.30        # world angle of the stance thigh (pitch + hip pitch)
    stance_knee: float = -0.08
    stance_foot_pitch: float = 0.20   # toes up
    stance_hip_roll: float = 0.05
    swing_thigh: float = -0.30
    swing_knee: float = -0.60
    swing_foot_pitch: float = -0.40
    swing_hip_roll: float = -0.05
    speed: float = 0.8                # forward speed of the hips (m/s)
    lateral_speed: float = 0.10       # toward the stance side (+x)
    swing_thigh_rate: float = 1.5
    swing_knee_rate: float = -2.0


def heel_strike_state(model, pose: DemoPose | None = None) -> np.ndarray:
    """A state on the heel-roll manifold ``X_1``: heel at the origin, ``J_1 qd = 0``.

    The stance leg rotates forward about its heel at ``pose.speed / leg length`` with the torso
    angle fixed and the ankle locked (the foot rotates toes-down with the leg); the base
    translational velocity is then the unique one that keeps the heel at rest.
    """
    p = pose or DemoPose()
    q = np.zeros(N_Q)
    q[_PITCH] = p.torso_pitch
    q[_ST["hip_pitch"]] = p.stance_thigh - p.torso_pitch
    q[_ST["knee"]] = p.stance_knee
    q[_ST["ankle"]] = p.stance_foot_pitch - (p.stance_thigh + p.stance_knee)
    q[_ST["hip_roll"]] = p.stance_hip_roll
    q[_SW["hip_pitch"]] = p.swing_thigh - p.torso_pitch
    q[_SW["knee"]] = p.swing_knee
    q[_SW["ankle"]] = p.swing_foot_pitch - (p.swing_thigh + p.swing_knee)
    q[_SW["hip_roll"]] = p.swing_hip_roll
    q = place_on_ground(model, q, "st_h")
    par = model.params
    leg = par["l_thigh"] + par["l_shank"] + par["ankle_height"]
    qd = np.zeros(N_Q)
    qd[_ST["hip_pitch"]] = -p.speed / leg
    qd[_ST["hip_roll"]] = p.lateral_speed / leg
    qd[_SW["hip_pitch"]] = p.swing_thigh_rate
    qd[_SW["knee"]] = p.swing_knee_rate
    qd[_SW["hip_roll"]] = p.lateral_speed / leg
    J = model.point_jacobian("st_h", q)
    qd[:3] = -J[:, 3:] @ qd[3:]  # J[:, :3] is the identity
    return np.concatenate([q, qd])


def demo_walk_start(model, heel_lift_theta: float = 0.12, pose: DemoPose | None = None,
                    **gains):
    """A hybrid model, a heel-strike initial state and a feedback that walks at least one step.

    Parameters
    ----------
    model : BipedModel
    heel_lift_theta : float
        Hip lead over the stance heel (m) at which the flat-foot phase ends.
    pose : DemoPose, optional
        The initial heel-strike pose and velocity.
    **gains
        Overrides of :class:`DemoController` attributes.

    Returns
    -------
    hybrid_model : HybridModel
    x0 : ndarray (28,)
        On the heel-roll manifold ``X_1``.
    controller : DemoController
        Callable ``controller(phase, t, x) -> u (8,)``.

    Examples
    --------
    >>> hybrid, x0, ctrl = demo_walk_start(BipedModel())
    >>> hybrid.simulate(x0, ctrl, n_steps=1).status
    'completed'
    """
    hybrid = HybridModel(model, heel_lift_theta=heel_lift_theta)
    x0 = heel_strike_state(model, pose)
    return hybrid, x0, DemoController(model, **gains)
