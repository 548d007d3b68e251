"""Meshcat replay: relabeled simulation -> physical world (walkbmi.hybrid.worldframe), scene tree
(walkbmi.viz.scene), offline HTML (walkbmi.viz.page, walkbmi.viz.replay), headless Chromium."""
import base64
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time

import numpy as np
import pytest

pytest.importorskip("meshcat")

from walkbmi.coordinates import IDX, LEGS, POINT_NAMES  # noqa: E402
from walkbmi.hybrid import worldframe  # noqa: E402
from walkbmi.model import kinematics  # noqa: E402
from walkbmi.viz import page, replay, scene  # noqa: E402

N_STEPS = 3


@pytest.fixture(scope="module")
def walk(closed_loop, orbit):
    from walkbmi.control.params import xi0

    cl = closed_loop
    traj = cl.hybrid.simulate(orbit.x_star, cl.controller(xi0()), n_steps=N_STEPS)
    assert traj.status == "completed", traj.reason
    return traj, cl.hybrid.model


@pytest.fixture(scope="module")
def frames(walk):
    traj, model = walk
    return worldframe.world_configurations(traj, fps=30.0, model=model)


@pytest.fixture(scope="module")
def html_file(walk, tmp_path_factory):
    traj, model = walk
    return replay.replay_html(traj, tmp_path_factory.mktemp("replay") / "walk.html", model=model)


def _points(model, q):
    """Foot points by the generated code (independent of the numpy tree walk of kinematics)."""
    return {n: model.point(n, q) for n in POINT_NAMES}


def _stance(step):
    """The model leg that is the physical stance leg of ``step`` (legs alternate)."""
    return LEGS[step % 2]


def _processes(pattern):
    """(pid, ppid, cmdline) of live processes whose command line contains ``pattern``."""
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
            with open(f"/proc/{pid}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except OSError:  # exited meanwhile
            continue
        if pattern in cmd and int(pid) != os.getpid():
            out.append((int(pid), ppid, cmd))
    return out


def _meshcat_servers_of_this_process():
    return [p for p in _processes("meshcat") if p[1] == os.getpid()
            and ("zmqserver" in p[2] or "meshcat-server" in p[2])]


# ------------------------------------------------------------------------- world coordinates


def test_world_segments_feet_continuous_and_stance_fixed(walk):
    traj, model = walk
    segs = worldframe.world_segments(traj, model)
    assert [s[:2] for s in segs] == [(s.phase, s.step) for s in traj.segments]
    for (ph, step, t, q), nxt in zip(segs, segs[1:] + [None]):
        st = _stance(step)
        first, last = _points(model, q[0]), _points(model, q[-1])
        # The physical stance foot does not move: heel in phases 1-2, toes in 3 (toe roll).
        fixed = [f"{st}_h"] if ph in (1, 2) else [f"{st}_rt", f"{st}_lt"]
        for k in fixed:
            drift = max(np.linalg.norm(model.point(k, qi) - first[k]) for qi in q)
            assert drift < 1e-6, (ph, step, k, drift)
            # on the ground (the orbit's flat foot is rolled by ~1e-5 rad: toes at +-4e-6 m)
            assert abs(first[k][2]) < 1e-5, (ph, step, k, first[k])
        if nxt is None:
            continue
        q_next = nxt[3][0]
        jump = max(np.linalg.norm(_points(model, q_next)[k] - last[k]) for k in POINT_NAMES)
        assert jump < 1e-6, (ph, step, jump)
        # Configurations do not jump at resets, in any coordinate (a wrong mirror would flip
        # the torso x, yaw and roll even with the heels matched).
        np.testing.assert_allclose(q_next, q[-1], atol=1e-9)
        if nxt[1] != step:  # heel strike: the old swing heel is the new stance heel
            sw = LEGS[1 - LEGS.index(st)]
            np.testing.assert_allclose(model.point(f"{sw}_h", q_next), last[f"{sw}_h"],
                                       atol=1e-6)
            assert abs(last[f"{sw}_h"][2]) < 1e-6


def test_world_frame_takes_a_trajectory_or_its_segments(walk, frames):
    traj, model = walk
    times, q = worldframe.world_configurations(traj.segments, fps=30.0, model=model)
    np.testing.assert_array_equal(times, frames[0])
    np.testing.assert_array_equal(q, frames[1])


def test_replay_is_the_public_entry_of_the_pieces():
    assert replay.world_configurations is worldframe.world_configurations
    assert replay.world_segments is worldframe.world_segments
    assert replay.StaticWindow is page.StaticWindow
    for name in ("build_scene", "animation", "body_paths", "joint_transforms", "set_camera",
                 "ROOT", "COLORS"):
        assert getattr(replay, name) is getattr(scene, name)


def test_world_configurations_walk_forward(walk, frames):
    traj, model = walk
    times, q = frames
    dt = np.diff(times)
    np.testing.assert_allclose(dt, 1 / 30.0, rtol=1e-9)
    assert times[0] == traj.segments[0].t[0]
    assert traj.segments[-1].t[-1] - 1 / 30.0 < times[-1] <= traj.segments[-1].t[-1]
    # torso y grows step by step, about a step length each
    y = q[:, IDX["y"]]
    step_of = np.array([next(s.step for s in traj.segments if s.t[0] <= t <= s.t[-1])
                        for t in times])
    y_start = [y[step_of == k][0] for k in range(N_STEPS)]
    assert np.all(np.diff(y_start) > 0.2), y_start
    assert y[-1] - y[0] > 0.2 * N_STEPS
    # the physical right leg (model st: hip at +x) stays on the right, though the
    # simulation swaps legs every step
    for qi in q[::5]:
        p = _points(model, qi)
        assert p["st_h"][0] > p["sw_h"][0] + 0.1
    # no frame-to-frame jump of a foot point beyond what walking speeds allow
    pts = np.array([[model.point(n, qi) for n in POINT_NAMES] for qi in q])
    assert np.max(np.linalg.norm(np.diff(pts, axis=0), axis=2)) < 0.15


def test_world_configurations_interpolates_segments(walk, frames):
    traj, model = walk
    times, q = frames
    segs = [s for s in worldframe.world_segments(traj, model) if s.t[-1] > s.t[0]]
    ph, step, t, qs = segs[1]
    inside = (times > t[0]) & (times < t[-1])
    assert inside.sum() >= 3
    for j in (IDX["y"], IDX["st_knee"], IDX["sw_hip_pitch"]):
        np.testing.assert_allclose(q[inside, j], np.interp(times[inside], t, qs[:, j]),
                                   atol=1e-12)
    with pytest.raises(ValueError):
        worldframe.world_configurations(traj, fps=0.0)


def test_joint_transforms_compose_to_forward_kinematics(model, rng):
    p = model.params.values
    paths = scene.body_paths(p)
    for _ in range(3):
        q = rng.uniform(-0.6, 0.6, 14)
        local = scene.joint_transforms(p, q)
        fk = kinematics.forward_kinematics(p, q)
        world = {}
        for b in kinematics.bodies(p):
            world[b.name] = (world[b.parent] if b.parent else np.eye(4)) @ local[b.name]
            # the node path nests exactly like the tree
            assert paths[b.name] == (paths[b.parent] if b.parent else scene.ROOT) + "/" + b.name
            np.testing.assert_allclose(world[b.name][:3, 3], fk[b.name][0], atol=1e-12)
            np.testing.assert_allclose(world[b.name][:3, :3], fk[b.name][1], atol=1e-12)
        # the foot drawing's sole is the contact triangle of the model
        for leg in LEGS:
            o, R = fk[f"{leg}_foot"]
            for k in ("h", "rt", "lt"):
                pos = next(pt.position for pt in kinematics.points(p) if pt.name == f"{leg}_{k}")
                np.testing.assert_allclose(world[f"{leg}_foot"][:3, :3] @ pos + o,
                                           model.point(f"{leg}_{k}", q), atol=1e-9)


# ---------------------------------------------------------------------------------- the HTML


def _commands(html):
    import umsgpack

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_html_self_contained_with_one_animation(html_file, frames, model):
    html = html_file.read_text(encoding="utf-8")
    assert "new MeshCat.Viewer(" in html
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?https?://""", html, re.I)
    cmds = _commands(html)
    kinds = [c["type"] for c in cmds]
    assert kinds.count("set_animation") == 1
    paths = scene.body_paths(model.params.values)
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for leg in LEGS:
        for seg in ("thigh", "shank", "foot"):
            assert f"/meshcat/{paths[f'{leg}_{seg}']}/visual" in objects
    assert f"/meshcat/{paths['torso']}/visual" in objects
    assert f"/meshcat/{scene.ROOT}/ground" in objects
    # one keyframe per frame for every body node, position and orientation
    times, q = frames
    anim = next(c for c in cmds if c["type"] == "set_animation")["animations"]
    clips = {a["path"]: a["clip"] for a in anim}
    assert set(clips) == {f"/meshcat/{v}" for v in paths.values()}
    kinds = {b.name: b.joint.kind for b in kinematics.bodies(model.params.values)}
    for name, clip in ((n, clips[f"/meshcat/{v}"]) for n, v in paths.items()):
        assert clip["fps"] == pytest.approx(30.0)
        # only the property the joint moves is animated: a slide's position, a hinge's rotation
        want = ".position" if kinds[name] == "prismatic" else ".quaternion"
        assert [t["name"] for t in clip["tracks"]] == [want], name
        for track in clip["tracks"]:
            np.testing.assert_allclose([k["time"] for k in track["keys"]],
                                       np.arange(times.size), atol=1e-9)
    # keyframe k of the y slide is the torso's y of frame k
    ytrack = clips[f"/meshcat/{paths['base_y']}"]["tracks"][0]
    np.testing.assert_allclose([k["value"][1] for k in ytrack["keys"]], q[:, IDX["y"]],
                               atol=1e-12)
    # keyframe k of the stance knee is a rotation by the knee angle about x: quaternion
    # (x, y, z, w) = (sin(a/2), 0, 0, cos(a/2))
    a = q[:, IDX["st_knee"]]
    knee = np.array([k["value"] for k in clips[f"/meshcat/{paths['st_shank']}"]["tracks"][0]
                     ["keys"]])
    knee *= np.sign(knee[:, 3:4])  # q and -q are the same rotation
    np.testing.assert_allclose(knee, np.column_stack([np.sin(a / 2), 0 * a, 0 * a,
                                                      np.cos(a / 2)]), atol=1e-12)
    # the constant part of every node's transform is set once, outside the animation
    static = {c["path"] for c in cmds if c["type"] == "set_transform"}
    assert {f"/meshcat/{v}" for v in paths.values()} <= static
    print(f"HTML {html_file.stat().st_size / 1e6:.2f} MB, {times.size} frames")


def test_write_html_starts_no_server_and_is_reproducible(frames, model, tmp_path):
    times, q = frames
    before = _meshcat_servers_of_this_process()
    a = replay.write_html(tmp_path / "a.html", model.params, times, q)
    b = replay.write_html(tmp_path / "sub" / "b.html", model, times, q)
    assert _meshcat_servers_of_this_process() == before == []
    assert a.read_bytes() == b.read_bytes()  # uuids derive from node names


def test_static_window_matches_meshcat_server(frames, model):
    """The server-free HTML is byte for byte what meshcat's own server process makes of the
    same commands (this catches a change upstream in how the in-process bridge is driven)."""
    import meshcat
    from meshcat.visualizer import ViewerWindow

    class Tee:
        def __init__(self, *windows):
            self.windows = windows

        def send(self, command):
            for w in self.windows:
                w.send(command)

    times, q = frames
    static = page.StaticWindow()
    server = ViewerWindow(zmq_url=None, start_server=True, server_args=[])
    try:
        # the process check below can see a live server
        assert [p[0] for p in _meshcat_servers_of_this_process()] == [server.server_proc.pid]
        vis = meshcat.Visualizer(window=Tee(static, server))
        replay.load_replay(vis, model.params, times[:6], q[:6])
        vis["extra/box"].set_object(meshcat.geometry.Box([0.1, 0.1, 0.1]))
        vis["extra/box"].set_property("visible", False)
        vis["extra/box"].set_object(meshcat.geometry.Sphere(0.1))  # clears the property
        vis["extra"].delete()
        assert static.get_scene() == server.get_scene()
    finally:
        server.zmq_socket.close(linger=0)
        server.server_proc.kill()
        server.server_proc.wait(timeout=10)
    assert _meshcat_servers_of_this_process() == []


# ------------------------------------------------------------------------- headless Chromium

CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu-sandbox",
                  "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-crash-reporter", "--no-first-run", "--hide-scrollbars"]


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


@pytest.mark.slow
def test_chromium_renders_biped_and_ground(html_file, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("no chromium binary on PATH (apt-get install chromium)")
    from PIL import Image

    png = tmp_path / "shot.png"
    # A private HOME and profile: the crashpad helpers, which leave chromium's process group,
    # then carry this path in their command line, so leftovers can be found by it.
    home = tempfile.mkdtemp(prefix="walkbmi-chromium-")
    cmd = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={home}/profile", "--window-size=800,600",
           "--virtual-time-budget=1000", f"--screenshot={png}", html_file.resolve().as_uri()]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env={**os.environ, "HOME": home}, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=90)
    finally:
        # only what this test started: chromium's process group, then stragglers by path
        kills = [(os.killpg, proc.pid)] + [(os.kill, p[0]) for p in _processes(home)]
        for kill, pid in kills:
            try:
                kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.wait(timeout=10)
        for _ in range(50):  # SIGKILLed children vanish once reaped by init
            if not _processes(home):
                break
            time.sleep(0.1)
        left = _processes(home)
        shutil.rmtree(home, ignore_errors=True)
    assert not left, f"chromium processes left behind: {left}"
    assert proc.returncode == 0 and png.exists(), out.decode(errors="replace")[-2000:]
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape == (600, 800, 3)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    colours = len(np.unique(img.reshape(-1, 3), axis=0))
    red_leg = np.mean((r > 120) & (g < 90) & (b < 90))     # the model's st leg, 0xd62728
    ground = np.mean((r > 100) & (r > g) & (g > b) & (r - b > 25))  # tan box, 0xc8b99a
    # Without WebGL the page is a blank canvas: one or two colours, no red, no tan.
    assert colours > 256 and img.std() > 10, (colours, img.std())
    assert red_leg > 1e-3, red_leg
    assert ground > 0.02, ground
