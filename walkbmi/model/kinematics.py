"""The kinematic tree of the biped, written once and read by the derivation and the URDF export.

Each :class:`Body` is attached to its parent by one joint (or rigidly, ``joint=None``): the joint
frame sits at ``offset`` in the parent frame, with all frames aligned in the zero configuration,
and rotates (``revolute``) or slides (``prismatic``) about its own ``axis``. The six floating-base
coordinates are a chain of massless bodies (x, y, z slides, then yaw, roll, pitch rotations), which
realizes ``R = Rz(yaw) Ry(roll) Rx(pitch)`` of :mod:`walkbmi.coordinates`.

The functions take a parameter mapping whose values may be numbers or symbols, so the same tree
serves the symbolic derivation and the numeric URDF. :func:`rotation`, :func:`joint_transform`,
:func:`forward_kinematics` and :func:`point_position` are the one numeric forward kinematics of
walkbmi (stick figures, the Meshcat scene, chaining replayed steps, rigid perturbations); the
generated code is the reference for dynamics and contact Jacobians.
"""
from __future__ import annotations

from dataclasses import dataclass

from walkbmi.coordinates import IDX, LEG_JOINTS, LEGS

AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


@dataclass(frozen=True)
class Joint:
    """A one-DOF joint driven by generalized coordinate ``q[index]``."""

    name: str
    kind: str  # "revolute" or "prismatic"
    axis: str  # "x", "y" or "z", in the body's own (joint) frame
    index: int


@dataclass(frozen=True)
class Body:
    """A rigid body of the tree: mass, COM and principal inertia in its own frame."""

    name: str
    parent: str | None
    joint: Joint | None
    offset: tuple
    mass: object = 0
    com: tuple = (0, 0, 0)
    inertia: tuple = (0, 0, 0)  # principal moments about the body axes through the COM


@dataclass(frozen=True)
class Point:
    """A contact point fixed in a body (heel and toe points of the feet)."""

    name: str
    body: str
    position: tuple


def bodies(p) -> list[Body]:
    """The bodies in tree order (every parent before its children)."""
    out = [
        Body("base_x", None, Joint("x", "prismatic", "x", IDX["x"]), (0, 0, 0)),
        Body("base_y", "base_x", Joint("y", "prismatic", "y", IDX["y"]), (0, 0, 0)),
        Body("base_z", "base_y", Joint("z", "prismatic", "z", IDX["z"]), (0, 0, 0)),
        Body("base_yaw", "base_z", Joint("yaw", "revolute", "z", IDX["yaw"]), (0, 0, 0)),
        Body("base_roll", "base_yaw", Joint("roll", "revolute", "y", IDX["roll"]), (0, 0, 0)),
        Body("torso", "base_roll", Joint("pitch", "revolute", "x", IDX["pitch"]), (0, 0, 0),
             p["m_torso"], (0, 0, p["c_torso"]),
             (p["Ixx_torso"], p["Iyy_torso"], p["Izz_torso"])),
    ]
    for leg, side in zip(LEGS, (1, -1)):  # the stance leg is the model's right leg (+x)
        j = {name: IDX[f"{leg}_{name}"] for name in LEG_JOINTS}
        out += [
            Body(f"{leg}_hip", "torso", Joint(f"{leg}_hip_roll", "revolute", "y", j["hip_roll"]),
                 (side * p["hip_half_width"], 0, 0)),
            Body(f"{leg}_thigh", f"{leg}_hip",
                 Joint(f"{leg}_hip_pitch", "revolute", "x", j["hip_pitch"]), (0, 0, 0),
                 p["m_thigh"], (0, 0, -p["c_thigh"]),
                 (p["Ixx_thigh"], p["Iyy_thigh"], p["Izz_thigh"])),
            Body(f"{leg}_shank", f"{leg}_thigh", Joint(f"{leg}_knee", "revolute", "x", j["knee"]),
                 (0, 0, -p["l_thigh"]), p["m_shank"], (0, 0, -p["c_shank"]),
                 (p["Ixx_shank"], p["Iyy_shank"], p["Izz_shank"])),
            Body(f"{leg}_foot", f"{leg}_shank", Joint(f"{leg}_ankle", "revolute", "x", j["ankle"]),
                 (0, 0, -p["l_shank"]), p["m_foot"], (0, p["foot_com_y"], p["foot_com_z"]),
                 (p["Ixx_foot"], p["Iyy_foot"], p["Izz_foot"])),
        ]
    return out


def points(p) -> list[Point]:
    """Heel (``h``), right toe (``rt``) and left toe (``lt``) of each foot, on the sole."""
    out = []
    for leg in LEGS:
        out += [
            Point(f"{leg}_h", f"{leg}_foot", (0, -p["heel_back"], -p["ankle_height"])),
            Point(f"{leg}_rt", f"{leg}_foot", (p["toe_half_width"], p["toe_front"],
                                               -p["ankle_height"])),
            Point(f"{leg}_lt", f"{leg}_foot", (-p["toe_half_width"], p["toe_front"],
                                               -p["ankle_height"])),
        ]
    return out


def parameter_values(params=None) -> dict:
    """Numeric parameter values of a model, whatever form the caller has.

    Parameters
    ----------
    params : BipedModel or BipedParameters or dict, optional
        ``None`` gives the packaged default parameters.

    Returns
    -------
    dict
        Parameter name -> value (SI units).

    Examples
    --------
    >>> p = parameter_values()
    >>> p["l_thigh"] > 0
    True
    """
    if params is None:
        from walkbmi.model.anthropometry import load_parameters

        return dict(load_parameters().values)
    if isinstance(params, dict):
        return params
    if hasattr(params, "params"):  # BipedModel
        params = params.params
    return dict(params.values)


def rotation(axis: str, a: float):
    """Rotation matrix (3, 3) by angle ``a`` (rad) about the ``"x"``, ``"y"`` or ``"z"`` axis.

    Parameters
    ----------
    axis : {"x", "y", "z"}
    a : float

    Returns
    -------
    ndarray (3, 3)
        Right-handed: ``rotation("z", pi / 2) @ (1, 0, 0) == (0, 1, 0)``.

    Examples
    --------
    >>> import numpy as np
    >>> np.round(rotation("z", np.pi / 2) @ [1.0, 0.0, 0.0], 12)
    array([0., 1., 0.])
    """
    import numpy as np

    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])




def joint_transform(body: Body, q):
    """Pose of ``body``'s frame in its parent's frame for configuration ``q``.

    Parameters
    ----------
    body : Body
        A body of :func:`bodies` (numeric parameters).
    q : array_like (14,)

    Returns
    -------
    offset : ndarray (3,)
        ``body.offset``, plus ``q_i`` along the axis for a prismatic joint.
    R : ndarray (3, 3)
        ``rotation(axis, q_i)`` for a revolute joint, the identity otherwise.

    Examples
    --------
    >>> from walkbmi.model.anthropometry import load_parameters
    >>> knee = next(b for b in bodies(load_parameters().values) if b.name == "st_shank")
    >>> o, R = joint_transform(knee, [0.0] * 14)
    >>> float(o[2]) < 0                    # the knee sits a thigh length below the hip
    True
    """
    import numpy as np

    o = np.asarray(body.offset, dtype=float)
    a = q[body.joint.index]
    if body.joint.kind == "prismatic":
        return o + np.asarray(AXES[body.joint.axis], dtype=float) * a, np.eye(3)
    return o, rotation(body.joint.axis, a)


def forward_kinematics(p, q) -> dict:
    """Numeric world pose of every body frame: name -> (origin (3,), rotation (3, 3)).

    A plain numpy walk down the tree (:func:`joint_transform` composed from the root), for
    drawing (stick figures, Meshcat) and for chaining replayed steps; the generated code is the
    reference for dynamics.

    Parameters
    ----------
    p : mapping
        Numeric parameter values (``BipedParameters`` or its ``values``).
    q : array_like (14,)

    Returns
    -------
    dict
        Body name -> (origin (3,), rotation (3, 3)) in the world frame.

    Examples
    --------
    >>> from walkbmi.model.anthropometry import load_parameters
    >>> poses = forward_kinematics(load_parameters().values, [0.0] * 14)
    >>> poses["torso"][0].tolist()
    [0.0, 0.0, 0.0]
    """
    import numpy as np

    poses = {}
    for b in bodies(p):
        o0, R0 = poses[b.parent] if b.parent else (np.zeros(3), np.eye(3))
        o, R = joint_transform(b, q)
        poses[b.name] = (o0 + R0 @ o, R0 @ R)
    return poses


def point_position(p, name: str, q, poses: dict | None = None):
    """World position of contact point ``name`` (e.g. ``"sw_h"``) for configuration ``q``.

    Parameters
    ----------
    p : mapping
        Numeric parameter values.
    name : str
        One of the :func:`points` (``st_h``, ``st_rt``, ..., ``sw_lt``).
    q : array_like (14,)
    poses : dict, optional
        :func:`forward_kinematics` of ``q``, if already computed.

    Returns
    -------
    ndarray (3,)

    Raises
    ------
    KeyError
        If ``name`` is not a contact point.

    Examples
    --------
    >>> from walkbmi.model.anthropometry import load_parameters
    >>> p = load_parameters().values
    >>> float(point_position(p, "st_h", [0.0] * 14)[2]) < 0   # below the hips
    True
    """
    import numpy as np

    pt = next((pt for pt in points(p) if pt.name == name), None)
    if pt is None:
        raise KeyError(f"no contact point {name!r}; have {[pt.name for pt in points(p)]}")
    o, R = (poses if poses is not None else forward_kinematics(p, q))[pt.body]
    return o + R @ np.asarray(pt.position, dtype=float)
