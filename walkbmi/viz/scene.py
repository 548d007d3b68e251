"""The biped as a Meshcat scene tree that mirrors the kinematic chain, and one Animation of a walk.

Every body of :func:`walkbmi.model.kinematics.bodies` is a Meshcat node under its parent's node
(``/meshcat/walkbmi/base_x/.../torso/st_hip/...``) and carries its joint transform
(:func:`walkbmi.model.kinematics.joint_transform`, so composed down the tree the nodes give the
model's forward kinematics); its drawing is a child node with a fixed transform
(``<body>/visual``). One :class:`meshcat.animation.Animation` holds a keyframe per frame for
every body node, on the one property its joint moves::

    vis = meshcat.Visualizer(window=StaticWindow())        # walkbmi.viz.page
    build_scene(vis, model.params)
    vis.set_animation(animation(model.params, times, q_world))
"""
from __future__ import annotations

import uuid
from types import SimpleNamespace

import numpy as np

from walkbmi.coordinates import IDX, LEGS, N_Q
from walkbmi.model import kinematics
from walkbmi.model.kinematics import parameter_values, rotation

#: Meshcat path (under ``/meshcat``) of the node that holds the whole replay.
ROOT = "walkbmi"
#: Colours: torso, the model's ``st`` leg (red) and ``sw`` leg (blue) as in :mod:`stick`, ground.
COLORS = {"torso": 0x8c8c8c, "st": 0xd62728, "sw": 0x1f77b4, "ground": 0xc8b99a,
          "joint": 0x333333}
_UUID_NS = uuid.UUID("6f1c0a52-3b7e-4d0e-9a55-0c6b1f0e7a11")


def body_paths(params) -> dict[str, str]:
    """Meshcat path of every body node (relative to ``/meshcat``), nested as the kinematic tree.

    Parameters
    ----------
    params : BipedModel or BipedParameters or dict

    Returns
    -------
    dict
        Body name -> path, e.g. ``"st_foot" -> "walkbmi/base_x/.../st_shank/st_foot"``.

    Examples
    --------
    >>> from walkbmi.viz import body_paths
    >>> body_paths(None)["base_y"]
    'walkbmi/base_x/base_y'
    """
    paths = {}
    for b in kinematics.bodies(parameter_values(params)):
        paths[b.name] = (paths[b.parent] if b.parent else ROOT) + "/" + b.name
    return paths


def homogeneous(R=None, t=None) -> np.ndarray:
    """The 4x4 transform with rotation ``R`` (default identity) and translation ``t`` (zero)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def joint_transforms(params, q) -> dict[str, np.ndarray]:
    """Homogeneous transform (4, 4) of every body node relative to its parent node.

    Parameters
    ----------
    params : BipedModel or BipedParameters or dict
    q : array_like (14,)

    Returns
    -------
    dict
        Body name -> :func:`walkbmi.model.kinematics.joint_transform` as a 4x4 matrix;
        composed down the tree they give :func:`walkbmi.model.kinematics.forward_kinematics`.

    Examples
    --------
    >>> from walkbmi.viz import joint_transforms
    >>> T = joint_transforms(None, np.zeros(14))
    >>> bool(T["st_hip"][0, 3] > 0)          # the model's st hip is at +x
    True
    """
    out = {}
    for b in kinematics.bodies(parameter_values(params)):
        o, R = kinematics.joint_transform(b, q)
        out[b.name] = homogeneous(R, o)
    return out


def _mesh(name: str, geometry, color: int, **material):
    """A Mesh with uuids derived from ``name``, so the same walk writes the same HTML."""
    import meshcat.geometry as g

    mat = g.MeshPhongMaterial(color=color, **material)
    mesh = g.Mesh(geometry, mat)
    for k, el in (("geometry", geometry), ("material", mat), ("object", mesh)):
        el.uuid = str(uuid.uuid5(_UUID_NS, f"{name}/{k}"))
    return mesh


def _foot_geometry(p):
    """Tetrahedron ankle-heel-toes; its sole face is the contact triangle (h, rt, lt)."""
    import meshcat.geometry as g

    leg = LEGS[0]
    sole = [np.asarray(pt.position, dtype=float) for pt in kinematics.points(p)
            if pt.body == f"{leg}_foot"]  # heel, right toe, left toe in the foot frame
    h, rt, lt = sole
    ankle = np.zeros(3)
    faces = [(h, lt, rt), (ankle, rt, lt), (ankle, h, rt), (ankle, lt, h)]
    # Unshared vertices per face: three.js then computes flat (per-face) normals.
    vertices = np.array([v for f in faces for v in f])
    return g.TriangularMeshGeometry(vertices, np.arange(12).reshape(4, 3))


def set_camera(vis, position, target=(0.0, 0.0, 0.0)) -> None:
    """Place Meshcat's default camera at world ``position`` (the viewer orbits the origin).

    Meshcat's camera sits in ``/Cameras/default/rotated`` (y up) and its orbit controls look at
    the world origin, so :func:`scene_shift` moves the *scene* to put ``target`` there instead.

    Parameters
    ----------
    vis : meshcat.Visualizer
    position, target : (3,) array_like
        World coordinates (z up).

    Examples
    --------
    >>> import meshcat
    >>> from walkbmi.viz import StaticWindow, set_camera
    >>> vis = meshcat.Visualizer(window=StaticWindow())
    >>> set_camera(vis, (2.0, -1.0, 0.5))
    >>> len(vis.window.commands())
    1
    """
    x, y, z = np.asarray(position, dtype=float) - np.asarray(target, dtype=float)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])


def build_scene(vis, params, extent=None) -> None:
    """Draw the biped (and a ground box) from Meshcat primitives in a tree like the model's.

    Parameters
    ----------
    vis : meshcat.Visualizer
        Any visualizer, e.g. ``meshcat.Visualizer(window=StaticWindow())``.
    params : BipedModel or BipedParameters or dict
        Segment lengths and foot geometry (``BipedModel().params``).
    extent : (x_min, x_max, y_min, y_max), optional
        Ground area in metres (default a 2 m square about the origin).

    Notes
    -----
    Node ``/meshcat/walkbmi/<...>/<body>`` is a body frame; its transform is the joint
    transform of :func:`joint_transforms` (set per frame by :func:`animation`). Drawings sit
    in ``<body>/visual``: a box torso from the hips up to twice its COM height, an axle
    between the hips, cylinders for thighs and shanks (Meshcat cylinders run along local y, so
    they are turned onto -z), a tetrahedron foot whose sole is the contact triangle.

    Examples
    --------
    >>> import meshcat
    >>> from walkbmi.viz import StaticWindow, build_scene
    >>> vis = meshcat.Visualizer(window=StaticWindow())
    >>> build_scene(vis, model.params)
    >>> len(vis.window.commands()) > 20
    True
    """
    import meshcat.geometry as g

    p = parameter_values(params)
    paths = body_paths(p)
    hw, lt, ls = p["hip_half_width"], p["l_thigh"], p["l_shank"]
    torso_h = 2.0 * p["c_torso"]
    v = vis[paths["torso"] + "/visual"]
    v.set_object(_mesh("torso", g.Box([1.4 * hw, 0.14, torso_h]), COLORS["torso"]))
    v.set_transform(homogeneous(t=[0, 0, 0.5 * torso_h + 0.03]))
    v = vis[paths["torso"] + "/axle"]
    v.set_object(_mesh("axle", g.Cylinder(2 * hw, 0.035), COLORS["joint"]))
    v.set_transform(homogeneous(rotation("z", np.pi / 2)))  # cylinder y axis -> x axis
    down = homogeneous(rotation("x", np.pi / 2))  # cylinder y axis -> z axis
    for leg in LEGS:
        c = COLORS[leg]
        for seg, length, r in (("thigh", lt, 0.055), ("shank", ls, 0.04)):
            v = vis[paths[f"{leg}_{seg}"] + "/visual"]
            v.set_object(_mesh(f"{leg}_{seg}", g.Cylinder(length, r), c))
            v.set_transform(homogeneous(t=[0, 0, -0.5 * length]) @ down)
        for seg, r in (("shank", 0.05), ("foot", 0.04)):  # knee and ankle
            v = vis[paths[f"{leg}_{seg}"] + "/joint"]
            v.set_object(_mesh(f"{leg}_{seg}_joint", g.Sphere(r), COLORS["joint"]))
        vis[paths[f"{leg}_foot"] + "/visual"].set_object(
            _mesh(f"{leg}_foot", _foot_geometry(p), c))
    x0, x1, y0, y1 = extent if extent is not None else (-1.0, 1.0, -1.0, 1.0)
    v = vis[ROOT + "/ground"]
    v.set_object(_mesh("ground", g.Box([x1 - x0, y1 - y0, 0.02]), COLORS["ground"]))
    v.set_transform(homogeneous(t=[0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.0101]))
    # Meshcat's grid and axes lie in z = 0 of the viewer, which scene_shift moves to mid-height
    # of the robot; the ground box replaces them.
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    set_camera(vis, (2.2, -0.8, 0.5))  # on the right of the walker, a little behind


def scene_shift(q_world, follow: bool | None):
    """Where the scene root is moved so that the viewer's orbit centre (its origin) is the robot.

    Parameters
    ----------
    q_world : ndarray (F, 14)
    follow : bool or None
        Follow the torso along y frame by frame; None: only when the walk is longer than 2 m.

    Returns
    -------
    follow : bool
    shift : ndarray (F, 3) if following, else (3,)
        Translation of the ``ROOT`` node.
    """
    y = q_world[:, IDX["y"]]
    x = q_world[:, IDX["x"]]
    z_mid = 0.55 * float(np.mean(q_world[:, IDX["z"]]))
    if follow is None:
        follow = float(np.ptp(y)) > 2.0  # a long walk leaves any fixed view
    if follow:
        return follow, np.column_stack([np.full_like(y, -np.mean(x)), -y,
                                        np.full_like(y, -z_mid)])
    return follow, np.array([-np.mean(x), -0.5 * (y.min() + y.max()), -z_mid])


def animation(params, times, q_world, follow: bool | None = False):
    """One Meshcat animation of the whole rollout: a keyframe per frame for every body node.

    Parameters
    ----------
    params : BipedModel or BipedParameters or dict
    times : ndarray (F,)
        Frame times (uniform, as from :func:`walkbmi.hybrid.worldframe.world_configurations`).
    q_world : ndarray (F, 14)
        Physical configurations.
    follow : bool or None
        Also animate the scene root so the view follows the torso along y (None: only when the
        walk is longer than 2 m).

    Returns
    -------
    meshcat.animation.Animation
        Keyframe ``k`` at frame ``k`` with clip rate ``1 / dt``, so it plays in real time: a
        ``.position`` track for the slides (and the followed root), a ``.quaternion`` track for
        the hinges (the constant rest of each transform is the node's own).

    Raises
    ------
    ValueError
        If ``times`` and ``q_world`` do not have shapes (F,) and (F, 14).

    Examples
    --------
    Two frames of the gait's first pose, 1/30 s apart:

    >>> from walkbmi.viz import animation
    >>> q = np.tile(gait.phases[1]["q"][0], (2, 1))
    >>> anim = animation(model.params, np.array([0.0, 1 / 30]), q)
    >>> anim.default_framerate
    30.0
    """
    from meshcat.animation import Animation, js_position, js_quaternion
    from meshcat.path import Path

    times = np.asarray(times, dtype=float)
    q_world = np.asarray(q_world, dtype=float)
    if times.ndim != 1 or q_world.shape != (times.size, N_Q):
        raise ValueError(f"need times (F,) and q_world (F, {N_Q}); got {times.shape}, "
                         f"{q_world.shape}")
    fps = 1.0 / float(np.median(np.diff(times))) if times.size > 1 else 30.0
    p = parameter_values(params)
    paths = body_paths(p)
    anim = Animation(default_framerate=fps)
    root = SimpleNamespace(path=Path(("meshcat",)))  # Animation.at_frame reads only the path
    # A joint moves its node along one track only: a slide its position, a hinge its
    # quaternion. The other part of the node's transform is constant (set by load_replay), so
    # it gets no keyframes: that halves the page's animation data.
    slides = {b.name for b in kinematics.bodies(p) if b.joint.kind == "prismatic"}
    follow, shift = scene_shift(q_world, follow)
    for k, (t, q) in enumerate(zip(times, q_world)):
        frame = (t - times[0]) * fps  # == k for uniform frames
        with anim.at_frame(root, frame) as f:
            for name, T in joint_transforms(p, q).items():
                if name in slides:
                    f[paths[name]].set_property("position", "vector3", js_position(T))
                else:
                    f[paths[name]].set_property("quaternion", "quaternion", js_quaternion(T))
            if follow:
                f[ROOT].set_property("position", "vector3", js_position(homogeneous(t=shift[k])))
    return anim
