"""The one place that fixes the generalized coordinates, the inputs and their order.

Every module reads names, indices and the input matrix ``B`` from here; nothing else in walkbmi
hard-codes a coordinate index.

World frame: z up, y the walking direction, x lateral (to the right of a walker facing +y).
The torso frame is placed at the midpoint between the hip joints. Its orientation is
``R = Rz(yaw) @ Ry(roll) @ Rx(pitch)``: yaw about the vertical, roll about the walking direction,
pitch about the lateral axis.

``q`` (n_q = 14) = torso (x, y, z, yaw, roll, pitch), then the stance leg, then the swing leg,
each leg (hip roll, hip pitch, knee, ankle pitch). The stance leg is the *right* leg of the model
(its hip at +x); after each step the relabeling map mirrors the robot in the sagittal plane so
that the new stance leg is again the model's right leg (see :data:`MIRROR_SIGNS`).

Joint axes: hip roll about the thigh's y axis (the walking direction), hip pitch, knee and ankle
pitch about the lateral x axis. A positive pitch-type angle swings the distal segment forward
(so knee flexion is *negative*).
"""
from __future__ import annotations

import numpy as np

BASE_NAMES = ("x", "y", "z", "yaw", "roll", "pitch")
LEG_JOINTS = ("hip_roll", "hip_pitch", "knee", "ankle")
LEGS = ("st", "sw")

Q_NAMES: tuple[str, ...] = BASE_NAMES + tuple(f"{leg}_{j}" for leg in LEGS for j in LEG_JOINTS)
N_Q = len(Q_NAMES)  # 14
N_BASE = len(BASE_NAMES)  # 6
N_U = N_Q - N_BASE  # 8 actuators, one per leg joint
N_X = 2 * N_Q  # 28

#: index of each coordinate by name, e.g. ``IDX["st_ankle"] == 9``
IDX = {name: i for i, name in enumerate(Q_NAMES)}
TRANSLATION = (IDX["x"], IDX["y"], IDX["z"])
ORIENTATION = (IDX["yaw"], IDX["roll"], IDX["pitch"])
#: the 11 non-translational coordinates (torso Euler angles + 8 joints)
NON_TRANSLATIONAL = tuple(range(3, N_Q))
ACTUATED = tuple(range(N_BASE, N_Q))
#: input names: one torque per leg joint, in the order of ``q[6:]``
U_NAMES: tuple[str, ...] = Q_NAMES[N_BASE:]

#: foot contact points: heel, right toe, left toe of the stance and the swing foot
FOOT_POINTS = ("h", "rt", "lt")
POINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{p}" for leg in LEGS for p in FOOT_POINTS)

#: sign of each coordinate under the sagittal mirror x -> -x (yaw, roll, hip roll and x flip)
MIRROR_SIGNS = np.array([-1 if n in ("x", "yaw", "roll") or n.endswith("hip_roll") else 1
                         for n in Q_NAMES], dtype=float)
#: permutation that swaps stance and swing legs (applied together with MIRROR_SIGNS)
SWAP_LEGS = np.array(list(range(N_BASE))
                     + list(range(N_BASE + 4, N_BASE + 8)) + list(range(N_BASE, N_BASE + 4)))


def input_matrix() -> np.ndarray:
    """Input distribution matrix ``B = [0_{6x8}; I_8]`` of equation (2).

    Returns
    -------
    ndarray, shape (14, 8)
        Zero rows for the six base coordinates, the identity for the eight actuated joints.

    Examples
    --------
    >>> from walkbmi.coordinates import input_matrix
    >>> B = input_matrix()
    >>> B.shape, bool(np.all(B[:6] == 0)), bool(np.array_equal(B[6:], np.eye(8)))
    ((14, 8), True, True)
    """
    B = np.zeros((N_Q, N_U))
    B[N_BASE:, :] = np.eye(N_U)
    return B
