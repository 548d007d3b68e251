"""A hand-tuned demo walker: one heel-strike pose and a smooth joint-space feedback that walks.

This is *not* the paper's controller (that is the virtual-constraint family of Section III,
tuned by the BMI of Section IV). It exists so the hybrid model can be exercised end to end
before a gait is optimized: notebook 02, ``tests/test_hybrid.py`` and ``bench/bench_hybrid.py``
need a closed loop that goes through all three domains and both impacts. It is an example, not
part of the library: put this folder on ``sys.path`` to import it (see ``examples/README.md``).

>>> from walkbmi.model import BipedModel
>>> from demo_walker import demo_walk_start
>>> hybrid, x0, controller = demo_walk_start(BipedModel())
>>> traj = hybrid.simulate(x0, controller, n_steps=1, bilateral=True)  # not admissible
>>> traj.status, [e.kind for e in traj.events]
('completed', ['toe strike', 'heel lift', 'swing-heel strike'])

The feedback (:class:`DemoController`) is SIMBICON-like (Yin, Loken, van de Panne, SIGGRAPH
2007): joint-space PD laws whose references are smooth (C1) functions of the phasing variable
``s = y_hip - y_stance_heel``; it depends on the state and the phase index only, never on time.

* torso pitch and roll, unactuated, are regulated through the stance hip: the stance hip torque
  is minus the desired torso torque minus the swing hip torque (the hips are the only joints that
  act on the torso), with a gravity feed-forward on the stance hip roll;
* the swing thigh tracks a world-frame angle that swings forward with ``s`` and retracts a little
  before the strike; the swing knee is flexed early in the step for clearance and extended
  before the strike; the swing foot is held level, then toes-up, so the heel lands first (forward
  and lateral velocity corrections of the foot placement exist but are off by default);
* the stance knee is held slightly flexed; in the heel-roll phase the stance ankle lowers the
  foot softly toward the ground (PD on the foot's world pitch); from mid flat-foot on it ramps up
  a plantar-flexion (push-off) torque, continuous across the heel lift, which brings the centre of
  pressure to the toe line by the heel lift and lifts the heel in the toe-roll phase.

With the defaults it walks about 48 steps (1.0 m/s on average, heel-to-heel steps of 0.65 m in
0.62 s) until a slow yaw drift (the heel-roll phase is free to turn about the heel point; nothing
steers) ends it. It is not admissible everywhere: with the torso upright, hips 0.33 m apart and no
ankle roll joint, the centre of mass stays 0.15-0.19 m to the inside of the stance foot, so the
flat-foot centre of pressure lies outside the foot laterally and in the toe-roll phase one toe
pulls on the ground; the friction cone is exceeded for a few milliseconds after each heel
strike, while the heel is lightly loaded. ``Trajectory.violations`` lists them.

Angles follow :mod:`walkbmi.coordinates`: positive pitch-type joint angles swing the distal
segment forward (+y), knee flexion is negative, and the world pitch of a foot is approximately
``pitch + hip_pitch + knee + ankle`` (positive = toes up).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walkbmi.coordinates import IDX, N_Q, N_U, U_NAMES
from walkbmi.hybrid import guards as G
from walkbmi.hybrid.simulator import HybridModel, place_on_ground

_ROLL, _PITCH = IDX["roll"], IDX["pitch"]
_JOINTS = ("hip_roll", "hip_pitch", "knee", "ankle")
_ST = {j: IDX[f"st_{j}"] for j in _JOINTS}
_SW = {j: IDX[f"sw_{j}"] for j in _JOINTS}
_U_ST_HR, _U_ST_HP, _U_ST_K, _U_ST_A = (U_NAMES.index(f"st_{j}") for j in _JOINTS)
_U_SW_HR, _U_SW_HP, _U_SW_K, _U_SW_A = (U_NAMES.index(f"sw_{j}") for j in _JOINTS)


def _ramp(s: float, s0: float, s1: float) -> float:
    """C1 smoothstep from 0 (``s <= s0``) to 1 (``s >= s1``)."""
    r = min(max((s - s0) / (s1 - s0), 0.0), 1.0)
    return r * r * (3.0 - 2.0 * r)


@dataclass
class DemoController:
    """Smooth state feedback ``u = controller(phase, t, x)`` for :func:`demo_walk_start`.

    Every attribute is a gain (N m/rad, N m s/rad), a torque (N m) or a reference (rad; the
    ``*_s0``, ``*_s1`` ramp limits in m of the phasing variable ``s``). Time ``t`` is not used:
    the law depends on the phase index and the state only. ``push_s1`` is best kept near the
    heel-lift threshold of the hybrid model.
    """

    model: object = field(repr=False)
    # torso, through the stance hip
    torso_pitch_ref: float = -0.125      # slight forward lean
    kp_torso: float = 900.0
    kd_torso: float = 120.0
    kp_torso_roll: float = 900.0
    kd_torso_roll: float = 120.0
    roll_feedforward: bool = True       # stance hip roll carries torso + swing leg
    # swing hip pitch: world thigh angle start -> peak (s0..s1), then retraction to end
    swing_thigh_start: float = -0.30
    swing_thigh_peak: float = 0.50
    swing_thigh_end: float = 0.086
    swing_s0: float = -0.25
    swing_s1: float = 0.09
    retract_s0: float = 0.291
    retract_s1: float = 0.401
    swing_velocity_gain: float = 0.0   # rad per m/s of forward speed above the reference
    swing_velocity_ref: float = 0.9
    kp_swing_hip: float = 725.0
    kd_swing_hip: float = 50.0
    # swing knee: flexed early, extended from knee_s0 to knee_s1
    swing_knee_flexed: float = -0.73
    swing_knee_extended: float = -0.05
    swing_knee_s0: float = 0.05
    swing_knee_s1: float = 0.15
    kp_swing_knee: float = 200.0
    kd_swing_knee: float = 15.0
    # swing ankle: world foot pitch, level in mid-swing, toes up before the strike
    swing_foot_pitch_mid: float = 0.02
    swing_foot_pitch: float = 0.17
    swing_foot_s0: float = 0.17
    swing_foot_s1: float = 0.21
    kp_swing_ankle: float = 55.0
    kd_swing_ankle: float = 2.0
    # swing hip roll: world leg roll (feet under the hips, foot level at the strike)
    swing_roll_ref: float = -0.005
    swing_roll_velocity_gain: float = 0.0
    kp_swing_roll: float = 400.0
    kd_swing_roll: float = 40.0
    # stance knee
    stance_knee_ref: float = -0.063
    kp_stance_knee: float = 800.0
    kd_stance_knee: float = 60.0
    # stance ankle: soft landing (phase 1), push-off ramp (phases 2 and 3)
    landing_foot_pitch: float = -0.05
    kp_ankle_heel_roll: float = 24.0
    kd_ankle_heel_roll: float = 8.6
    kd_ankle_flat: float = 0.83
    push_torque: float = 171.0
    push_s0: float = 0.125
    push_s1: float = 0.296
    kd_ankle_push: float = 5.0

    def __post_init__(self):
        p = self.model.params
        upper = p["m_torso"] + p["m_thigh"] + p["m_shank"] + p["m_foot"]
        self._roll_gravity = upper * p["g"] * p["hip_half_width"]

    def phasing(self, x) -> float:
        """``s = y_hip - y_stance_heel`` (m): how far the hips are ahead of the stance heel."""
        return G.hip_ahead_of_heel(self.model, x)

    def __call__(self, phase: int, t: float, x) -> np.ndarray:
        # plain Python floats: a dozen scalar numpy operations would cost more than the dynamics
        s = float(self.phasing(x))
        xl = x.tolist()
        q, qd = xl[:N_Q], xl[N_Q:]
        roll, pitch, droll, dpitch = q[_ROLL], q[_PITCH], qd[_ROLL], qd[_PITCH]
        vx, vy = qd[IDX["x"]], qd[IDX["y"]]
        st_hp, st_k, st_a = q[_ST["hip_pitch"]], q[_ST["knee"]], q[_ST["ankle"]]
        dst_hp, dst_k, dst_a = qd[_ST["hip_pitch"]], qd[_ST["knee"]], qd[_ST["ankle"]]
        sw_hr, sw_hp, sw_k, sw_a = (q[_SW[j]] for j in _JOINTS)
        dsw_hr, dsw_hp, dsw_k, dsw_a = (qd[_SW[j]] for j in _JOINTS)

        # swing hip pitch: world thigh angle (pitch + hip pitch) moving forward with s
        a = _ramp(s, self.swing_s0, self.swing_s1)
        r = _ramp(s, self.retract_s0, self.retract_s1)
        thigh_ref = (1 - a) * self.swing_thigh_start + a * self.swing_thigh_peak \
            + r * (self.swing_thigh_end - self.swing_thigh_peak) \
            + self.swing_velocity_gain * (vy - self.swing_velocity_ref)
        u_sw_hp = -self.kp_swing_hip * (pitch + sw_hp - thigh_ref) \
            - self.kd_swing_hip * (dpitch + dsw_hp)
        # swing hip roll: world leg roll (roll + hip roll), optional lateral velocity feedback
        roll_ref = self.swing_roll_ref + self.swing_roll_velocity_gain * vx
        u_sw_hr = -self.kp_swing_roll * (roll + sw_hr - roll_ref) \
            - self.kd_swing_roll * (droll + dsw_hr)
        # swing knee: flexed early, extended before the strike
        b = _ramp(s, self.swing_knee_s0, self.swing_knee_s1)
        knee_ref = (1 - b) * self.swing_knee_flexed + b * self.swing_knee_extended
        u_sw_k = -self.kp_swing_knee * (sw_k - knee_ref) - self.kd_swing_knee * dsw_k
        # swing ankle: world foot pitch, level in mid-swing, toes up before the strike
        c = _ramp(s, self.swing_foot_s0, self.swing_foot_s1)
        foot_ref = (1 - c) * self.swing_foot_pitch_mid + c * self.swing_foot_pitch
        u_sw_a = -self.kp_swing_ankle * (pitch + sw_hp + sw_k + sw_a - foot_ref) \
            - self.kd_swing_ankle * (dpitch + dsw_hp + dsw_k + dsw_a)

        # torso through the stance hip: the torque on the torso is -(u_st_hip + u_sw_hip)
        tau_pitch = -self.kp_torso * (pitch - self.torso_pitch_ref) - self.kd_torso * dpitch
        tau_roll = -self.kp_torso_roll * roll - self.kd_torso_roll * droll
        if self.roll_feedforward:  # the stance hip carries torso + swing leg at hip_half_width
            tau_roll += self._roll_gravity
        u_st_hp = -tau_pitch - u_sw_hp
        u_st_hr = -tau_roll - u_sw_hr

        # stance knee and ankle
        u_st_k = -self.kp_stance_knee * (st_k - self.stance_knee_ref) \
            - self.kd_stance_knee * dst_k
        if phase == 1:  # world foot pitch lowered softly toward the ground
            u_st_a = -self.kp_ankle_heel_roll * (pitch + st_hp + st_k + st_a
                                                 - self.landing_foot_pitch) \
                - self.kd_ankle_heel_roll * (dpitch + dst_hp + dst_k + dst_a)
        else:  # plantar flexion (push-off) torque growing with s, continuous at heel lift
            kd = self.kd_ankle_flat if phase == 2 else self.kd_ankle_push
            u_st_a = -self.push_torque * _ramp(s, self.push_s0, self.push_s1) - kd * dst_a
        u = np.empty(N_U)
        u[_U_ST_HR], u[_U_ST_HP], u[_U_ST_K], u[_U_ST_A] = u_st_hr, u_st_hp, u_st_k, u_st_a
        u[_U_SW_HR], u[_U_SW_HP], u[_U_SW_K], u[_U_SW_A] = u_sw_hr, u_sw_hp, u_sw_k, u_sw_a
        return u


@dataclass
class DemoPose:
    """Heel-strike pose and velocity of :func:`demo_walk_start` (rad, rad/s, m/s)."""

    torso_pitch: float = -0.12
    stance_thigh: float = 0.25        # world angle of the stance thigh (pitch + hip pitch)
    stance_knee: float = -0.063
    stance_foot_pitch: float = 0.20   # toes up
    stance_hip_roll: float = 0.0
    swing_thigh: float = -0.25
    swing_knee: float = -0.60
    swing_foot_pitch: float = -0.40
    swing_hip_roll: float = 0.0
    speed: float = 1.0                # forward speed of the stance leg's rotation (m/s)
    lateral_speed: float = 0.10       # toward the stance side (+x)
    swing_thigh_rate: float = 1.5
    swing_knee_rate: float = -2.0


def heel_strike_state(model, pose: DemoPose | None = None) -> np.ndarray:
    """A state on the heel-roll manifold ``X_1``: heel at the origin, ``J_1 qd = 0``.

    The stance leg rotates forward about its heel at ``pose.speed / leg length`` with the torso
    angle fixed and the ankle locked (the foot rotates toes-down with the leg); the swing leg
    swings forward with its knee flexing. The base translational velocity is then the unique one
    that keeps the heel at rest (``J_1`` has the identity in its translational columns).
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


def demo_walk_start(model, heel_lift_theta: float = 0.236, pose: DemoPose | None = None,
                    **gains):
    """A hybrid model, a heel-strike initial state and a feedback that walks at least one step.

    Parameters
    ----------
    model : BipedModel
    heel_lift_theta : float
        Hip lead over the stance heel (m) at which the flat-foot phase ends (the threshold of
        the default heel-lift guard, :func:`walkbmi.hybrid.guards.heel_lift`).
    pose : DemoPose, optional
        The initial heel-strike pose and velocity.
    **gains
        Overrides of :class:`DemoController` attributes.

    Returns
    -------
    hybrid_model : HybridModel
    x0 : ndarray (28,)
        On the heel-roll manifold ``X_1`` (:func:`heel_strike_state`; hips moving forward at
        about 1.0 m/s with the defaults).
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
