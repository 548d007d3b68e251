"""Meshcat replay of a walk, written as one self-contained HTML file that plays offline.

>>> times, q_world = world_configurations(traj, fps=30.0)      # physical world, uniform frames
>>> write_html("walk.html", BipedModel().params, times, q_world)
>>> replay_html(traj, "walk.html")                              # the two steps in one call

The simulator works in *relabeled* coordinates (the stance leg is always the model's ``st_`` leg
and every step starts at the origin); :func:`world_configurations` undoes the relabeling so the
replay shows one robot walking forward with alternating legs.

The scene mirrors the kinematic tree of :func:`walkbmi.model.kinematics.bodies`: every body is a
Meshcat node under its parent and carries its joint transform, its drawing is a child node with
a fixed transform (``<body>/visual``). One :class:`meshcat.animation.Animation` holds a keyframe
per frame for every body node.

How the HTML is made (no server)
--------------------------------
meshcat-python's ``Visualizer.static_html()`` asks its ZMQ server for the scene tree, and the
server answers with the viewer's ``main.min.js`` inlined plus one base64 msgpack blob per stored
command. Running a server for that has two costs here: a ``meshcat-server`` child process
(``start_new_session=True``, so it survives a crashed test; meshcat only kills it ``atexit``) and
a ``Visualizer.close()`` that raises ``AttributeError`` in meshcat 0.3.2 (``ViewerWindow`` has
no ``close``). So :class:`StaticWindow` stands in for meshcat's ``ViewerWindow``: it keeps the
same scene tree (:mod:`meshcat.servers.tree`) with the server's update rules and renders the
same HTML template, byte for byte (``tests/test_replay.py`` compares it with a real server).
No process, no socket, no browser.
"""
from __future__ import annotations

import os
import uuid
from pathlib import Path as FilePath

import numpy as np

from walkbmi.coordinates import IDX, LEGS, N_Q
from walkbmi.model import kinematics

#: Meshcat path (under ``/meshcat``) of the node that holds the whole replay.
ROOT = "walkbmi"
#: Colours: torso, the model's ``st`` leg (red) and ``sw`` leg (blue) as in :mod:`stick`, ground.
COLORS = {"torso": 0x8c8c8c, "st": 0xd62728, "sw": 0x1f77b4, "ground": 0xc8b99a,
          "joint": 0x333333}
_UUID_NS = uuid.UUID("6f1c0a52-3b7e-4d0e-9a55-0c6b1f0e7a11")


# --------------------------------------------------------------------------------------------
# relabeled simulation -> physical world


def _values(params) -> dict:
    """Parameter dict from a BipedModel, BipedParameters, dict, or None (packaged default)."""
    if params is None:
        from walkbmi.model.anthropometry import load_parameters

        return dict(load_parameters().values)
    if isinstance(params, dict):
        return params
    if hasattr(params, "params"):  # BipedModel
        params = params.params
    return dict(params.values)


def _point(p, name: str, q) -> np.ndarray:
    """World position of contact point ``name`` (e.g. ``"sw_h"``) for configuration ``q``."""
    pt = next(pt for pt in kinematics.points(p) if pt.name == name)
    o, R = kinematics.forward_kinematics(p, q)[pt.body]
    return o + R @ np.asarray(pt.position, dtype=float)


def world_segments(trajectory, model=None) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """Undo the relabeling of every segment of a simulated walk (no resampling).

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory
    model : BipedModel or BipedParameters or dict, optional
        The model the walk was simulated with (default: the packaged parameters).

    Returns
    -------
    list of (phase, step, t (N,), q (N, 14))
        Physical configurations. The model's ``st_`` leg is the same physical leg throughout
        (it is the stance leg of even steps, the swing leg of odd steps).
    """
    from walkbmi.hybrid.impacts import mirror_matrix

    p = _values(model)
    S = mirror_matrix()
    xy = [IDX["x"], IDX["y"]]
    out = []
    step, offset, q_end = None, np.zeros(2), None
    k0 = trajectory.segments[0].step if trajectory.segments else 0
    for seg in trajectory.segments:
        k = seg.step - k0
        M = S if k % 2 else np.eye(N_Q)  # S @ S = I: even steps are in physical labels
        q = seg.x[:, :N_Q] @ M.T
        if seg.step != step and q_end is not None:
            # The new stance heel lands where the old swing heel struck: in physical labels
            # the old swing leg of step k-1 is the new stance leg of step k.
            new_stance = "sw_h" if k % 2 else "st_h"
            offset = (_point(p, new_stance, q_end) - _point(p, new_stance, q[0]))[:2]
        step = seg.step
        q[:, xy] += offset
        out.append((seg.phase, seg.step, np.asarray(seg.t, dtype=float), q))
        q_end = q[-1]
    return out


def world_configurations(trajectory, fps: float = 30.0, model=None):
    """Physical-world configurations of a simulated walk, resampled uniformly in time.

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory
        Output of :meth:`HybridModel.simulate` (relabeled coordinates, global segment times).
    fps : float
        Frames per second of the resampling.
    model : BipedModel or BipedParameters or dict, optional
        The model of the simulation (default: the packaged parameters); only its contact-point
        geometry is used, to chain the steps.

    Returns
    -------
    times : ndarray (F,)
        ``t_start + k / fps`` up to the end of the walk.
    q_world : ndarray (F, 14)
        Configurations in the physical world: odd steps mirrored back (``S q``) and every step
        shifted in (x, y) so feet and torso move continuously; linear interpolation in a segment.

    Examples
    --------
    >>> times, q = world_configurations(traj, fps=30.0)
    >>> q[:, IDX["y"]]           # torso progress along the walking direction
    """
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    segs = [s for s in world_segments(trajectory, model) if s[2][-1] > s[2][0]]
    if not segs:
        raise ValueError("trajectory has no segment of positive duration")
    t0, t1 = segs[0][2][0], segs[-1][2][-1]
    times = t0 + np.arange(int(np.floor((t1 - t0) * fps + 1e-9)) + 1) / fps
    q_world = np.empty((times.size, N_Q))
    # Segment i owns [t_i0, t_i1); the last one also its end point. A zero-length phase visit
    # (e.g. a walk started on the section) owns nothing and is skipped above.
    ends = np.array([s[2][-1] for s in segs])
    which = np.minimum(np.searchsorted(ends, times, side="right"), len(segs) - 1)
    for i, (_, _, t, q) in enumerate(segs):
        sel = which == i
        if np.any(sel):
            q_world[sel] = np.column_stack([np.interp(times[sel], t, q[:, j])
                                            for j in range(N_Q)])
    return times, q_world


# --------------------------------------------------------------------------------------------
# scene tree


def body_paths(params) -> dict[str, str]:
    """Meshcat path of every body node (relative to ``/meshcat``), nested as the kinematic tree."""
    paths = {}
    for b in kinematics.bodies(_values(params)):
        paths[b.name] = (paths[b.parent] if b.parent else ROOT) + "/" + b.name
    return paths


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]  # right-handed (i, j) plane
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def joint_transforms(params, q) -> dict[str, np.ndarray]:
    """Homogeneous transform (4, 4) of every body node relative to its parent node.

    ``T = Trans(offset) @ (Trans(axis * q_i) or Rot(axis, q_i))``; composed down the tree they
    give :func:`walkbmi.model.kinematics.forward_kinematics`.
    """
    out = {}
    for b in kinematics.bodies(_values(params)):
        T = np.eye(4)
        T[:3, 3] = np.asarray(b.offset, dtype=float)
        a = float(q[b.joint.index])
        if b.joint.kind == "prismatic":
            T[:3, 3] += a * np.asarray(kinematics.AXES[b.joint.axis], dtype=float)
        else:
            T[:3, :3] = _rot(b.joint.axis, a)
        out[b.name] = T
    return out


def _translation(v) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = v
    return T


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
    the world origin, so :func:`write_html` moves the *scene* to put ``target`` there instead.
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
    """
    import meshcat.geometry as g

    p = _values(params)
    paths = body_paths(p)
    hw, lt, ls = p["hip_half_width"], p["l_thigh"], p["l_shank"]
    torso_h = 2.0 * p["c_torso"]
    v = vis[paths["torso"] + "/visual"]
    v.set_object(_mesh("torso", g.Box([1.4 * hw, 0.14, torso_h]), COLORS["torso"]))
    v.set_transform(_translation([0, 0, 0.5 * torso_h + 0.03]))
    along_x = np.eye(4)
    along_x[:3, :3] = _rot("z", np.pi / 2)  # cylinder y axis -> x axis
    v = vis[paths["torso"] + "/axle"]
    v.set_object(_mesh("axle", g.Cylinder(2 * hw, 0.035), COLORS["joint"]))
    v.set_transform(along_x)
    down = np.eye(4)
    down[:3, :3] = _rot("x", np.pi / 2)  # cylinder y axis -> z axis
    for leg in LEGS:
        c = COLORS[leg]
        for seg, length, r in (("thigh", lt, 0.055), ("shank", ls, 0.04)):
            v = vis[paths[f"{leg}_{seg}"] + "/visual"]
            v.set_object(_mesh(f"{leg}_{seg}", g.Cylinder(length, r), c))
            v.set_transform(_translation([0, 0, -0.5 * length]) @ down)
        for seg, r in (("shank", 0.05), ("foot", 0.04)):  # knee and ankle
            v = vis[paths[f"{leg}_{seg}"] + "/joint"]
            v.set_object(_mesh(f"{leg}_{seg}_joint", g.Sphere(r), COLORS["joint"]))
        vis[paths[f"{leg}_foot"] + "/visual"].set_object(
            _mesh(f"{leg}_foot", _foot_geometry(p), c))
    x0, x1, y0, y1 = extent if extent is not None else (-1.0, 1.0, -1.0, 1.0)
    v = vis[ROOT + "/ground"]
    v.set_object(_mesh("ground", g.Box([x1 - x0, y1 - y0, 0.02]), COLORS["ground"]))
    v.set_transform(_translation([0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.0101]))
    # Meshcat's grid and axes lie in z = 0 of the viewer, which write_html moves to mid-height
    # of the robot; the ground box replaces them.
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    set_camera(vis, (2.2, -0.8, 0.5))  # on the right of the walker, a little behind


def _view(q_world, follow):
    """Where the scene is shifted so that the orbit centre (viewer origin) is the robot."""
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
        Frame times (uniform, as from :func:`world_configurations`).
    q_world : ndarray (F, 14)
        Physical configurations.
    follow : bool or None
        Also animate the scene root so the view follows the torso along y (None: only when the
        walk is longer than 2 m).

    Returns
    -------
    meshcat.animation.Animation
        Keyframe ``k`` at frame ``k`` with clip rate ``1 / dt``, so it plays in real time.
    """
    import meshcat
    from meshcat.animation import Animation

    times = np.asarray(times, dtype=float)
    q_world = np.asarray(q_world, dtype=float)
    if times.ndim != 1 or q_world.shape != (times.size, N_Q):
        raise ValueError(f"need times (F,) and q_world (F, {N_Q}); got {times.shape}, "
                         f"{q_world.shape}")
    fps = 1.0 / float(np.median(np.diff(times))) if times.size > 1 else 30.0
    p = _values(params)
    paths = body_paths(p)
    anim = Animation(default_framerate=fps)
    root = meshcat.Visualizer(window=StaticWindow())  # only its path is read
    follow, shift = _view(q_world, follow)
    for k, (t, q) in enumerate(zip(times, q_world)):
        frame = (t - times[0]) * fps  # == k for uniform frames
        with anim.at_frame(root, frame) as f:
            for name, T in joint_transforms(p, q).items():
                f[paths[name]].set_transform(T)
            if follow:
                f[ROOT].set_transform(_translation(shift[k]))
    return anim


# --------------------------------------------------------------------------------------------
# static HTML without a server


class StaticWindow:
    """In-memory stand-in for meshcat's ``ViewerWindow``: no server, no browser.

    ``meshcat.Visualizer(window=StaticWindow())`` accepts every scene command; the window keeps
    the scene tree with the rules of ``meshcat.servers.zmqserver`` (an object replaces the
    node's object and clears its properties, a transform or animation replaces the last one)
    and :meth:`get_scene` returns the HTML that the server returns for ``static_html()``.
    """

    def __init__(self):
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.server_proc = None  # nothing to close
        self.web_url = None

    def send(self, command) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        packed = umsgpack.packb(data)
        path = [e for e in data["path"].split("/") if e]
        kind = data["type"]
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                from meshcat.servers.tree import SceneTree

                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed
        else:
            raise ValueError(f"StaticWindow cannot handle a {kind!r} command")

    def commands(self) -> list[bytes]:
        """The stored msgpack commands in the order the HTML replays them."""
        from meshcat.servers.tree import walk

        out = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out += node.properties
            for blob in (node.transform, node.animation):
                if blob is not None:
                    out.append(blob)
        return out

    def get_scene(self) -> str:
        """The self-contained HTML of meshcat's ``static_html()`` (viewer JS inlined)."""
        from meshcat.servers.zmqserver import VIEWER_ROOT, create_command

        drawing_commands = "".join(create_command(c) for c in self.commands())
        with open(os.path.join(VIEWER_ROOT, "main.min.js")) as f:
            mainminjs_src = f.read()
        # Verbatim the template of meshcat/servers/zmqserver.py (0.3.2), handle_zmq "get_scene".
        html = """
                <!DOCTYPE html>
                <html>
                    <head> <meta charset=utf-8> <title>MeshCat</title> </head>
                    <body>
                        <div id="meshcat-pane">
                        </div>
                        <script>
                            {mainminjs}
                        </script>
                        <script>
                            var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
                            {commands}
                        </script>
                         <style>
                            body {{margin: 0; }}
                            #meshcat-pane {{
                                width: 100vw;
                                height: 100vh;
                                overflow: hidden;
                            }}
                        </style>
                        <script id="embedded-json"></script>
                    </body>
                </html>
            """.format(mainminjs=mainminjs_src, commands=drawing_commands)
        return html

    def _no_browser(self, *args, **kwargs):
        raise RuntimeError("StaticWindow has no server or browser; use static_html()")

    open = wait = get_image = request_web_url = _no_browser

    def close(self) -> None:
        """Nothing to close (``Visualizer.close()`` calls this)."""


def load_replay(vis, params, times, q_world, follow: bool | None = None,
                repetitions: int = 1) -> None:
    """Send the whole replay to a Meshcat visualizer: scene, first pose and the animation.

    Works with any window: :class:`StaticWindow` (what :func:`write_html` uses) or a live
    ``meshcat.Visualizer()`` (which starts a server that the caller must stop).

    Parameters
    ----------
    vis : meshcat.Visualizer
    params : BipedModel or BipedParameters or dict
    times, q_world : ndarray
        Frames from :func:`world_configurations`.
    follow : bool or None
        See :func:`animation`; when False the scene is centred on the whole walk.
    repetitions : int
        How many times the animation plays on opening.
    """
    p = _values(params)
    times, q_world = np.asarray(times, dtype=float), np.asarray(q_world, dtype=float)
    x, y = q_world[:, IDX["x"]], q_world[:, IDX["y"]]
    build_scene(vis, p, extent=(x.min() - 0.8, x.max() + 0.8, y.min() - 0.8, y.max() + 1.0))
    follow, shift = _view(q_world, follow)
    vis[ROOT].set_transform(_translation(shift[0] if follow else shift))
    paths = body_paths(p)
    for name, T in joint_transforms(p, q_world[0]).items():  # the pose before playing
        vis[paths[name]].set_transform(T)
    vis.set_animation(animation(p, times, q_world, follow=follow), play=True,
                      repetitions=repetitions)


def write_html(path, params, times, q_world, follow: bool | None = None,
               repetitions: int = 1) -> FilePath:
    """Write the replay as one self-contained HTML file (viewer JS inlined, plays offline).

    Parameters
    ----------
    path : str or Path
        Output file; parent folders are created.
    params : BipedModel or BipedParameters or dict
    times, q_world : ndarray
        Frames from :func:`world_configurations`.
    follow, repetitions
        See :func:`load_replay`.

    Returns
    -------
    Path
        The file written (about 1 MB for a few steps: the viewer JS is 0.85 MB). No server
        process is started and no browser is opened (see the module notes).

    Examples
    --------
    >>> times, q = world_configurations(traj)
    >>> write_html("figures/walk.html", BipedModel().params, times, q)
    """
    import meshcat

    vis = meshcat.Visualizer(window=StaticWindow())
    load_replay(vis, params, times, q_world, follow=follow, repetitions=repetitions)
    out = FilePath(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(vis.static_html(), encoding="utf-8")
    return out


def replay_html(trajectory, path, model=None, fps: float = 30.0, **kwargs) -> FilePath:
    """:func:`world_configurations` then :func:`write_html`: a simulated walk to an HTML file.

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory
    path : str or Path
    model : BipedModel or BipedParameters or dict, optional
        The simulation's model (default: the packaged parameters).
    fps : float
        Frame rate of the replay.
    **kwargs
        Passed to :func:`write_html` (``follow``, ``repetitions``).

    Examples
    --------
    >>> replay_html(traj, "figures/walk.html", model=hybrid.model)
    """
    times, q_world = world_configurations(trajectory, fps=fps, model=model)
    return write_html(path, model, times, q_world, **kwargs)
