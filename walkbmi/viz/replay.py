"""Meshcat replay of a walk, written as one self-contained HTML file that plays offline::

    times, q_world = world_configurations(traj, fps=30.0)      # physical world, uniform frames
    write_html("walk.html", BipedModel().params, times, q_world)
    replay_html(traj, "walk.html")                              # the two steps in one call

The pieces live where they belong, and this module puts them together:

* :mod:`walkbmi.hybrid.worldframe` undoes the simulator's stance/swing relabeling
  (:func:`world_segments`, :func:`world_configurations`);
* :mod:`walkbmi.viz.scene` draws the biped as a Meshcat tree that mirrors the model's kinematic
  chain (:func:`build_scene`, :func:`joint_transforms`) and makes one :func:`animation`;
* :mod:`walkbmi.viz.page` turns a scene into an offline page with meshcat's own
  ``static_html()``, without a server process (:class:`StaticWindow`).
"""
from __future__ import annotations

from pathlib import Path as FilePath

import numpy as np

from walkbmi.coordinates import IDX
from walkbmi.hybrid.worldframe import world_configurations, world_segments
from walkbmi.model.kinematics import parameter_values
from walkbmi.viz.page import StaticWindow, write_page
from walkbmi.viz.scene import (COLORS, ROOT, animation, body_paths, build_scene, homogeneous,
                               joint_transforms, scene_shift, set_camera)

__all__ = ["COLORS", "ROOT", "StaticWindow", "animation", "body_paths", "build_scene",
           "joint_transforms", "load_replay", "replay_html", "set_camera",
           "world_configurations", "world_segments", "write_html"]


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
        See :func:`walkbmi.viz.scene.animation`; when False the scene is centred on the whole
        walk.
    repetitions : int
        How many times the animation plays on opening.

    Examples
    --------
    >>> import meshcat
    >>> from walkbmi.viz import StaticWindow, load_replay
    >>> vis = meshcat.Visualizer(window=StaticWindow())
    >>> q = np.tile(gait.phases[1]["q"][0], (3, 1))
    >>> load_replay(vis, model.params, np.arange(3) / 30, q)
    >>> "new MeshCat.Viewer(" in vis.static_html()
    True
    """
    p = parameter_values(params)
    times, q_world = np.asarray(times, dtype=float), np.asarray(q_world, dtype=float)
    x, y = q_world[:, IDX["x"]], q_world[:, IDX["y"]]
    build_scene(vis, p, extent=(x.min() - 0.8, x.max() + 0.8, y.min() - 0.8, y.max() + 1.0))
    follow, shift = scene_shift(q_world, follow)
    vis[ROOT].set_transform(homogeneous(t=shift[0] if follow else shift))
    paths = body_paths(p)
    for name, T in joint_transforms(p, q_world[0]).items():  # the pose before playing
        vis[paths[name]].set_transform(T)
    vis.set_animation(animation(p, times, q_world, follow=follow), play=True,
                      repetitions=repetitions)


def write_html(path, params, times, q_world, follow: bool | None = None,
               repetitions: int = 1, caption: str | None = None) -> FilePath:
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
    caption : str, optional
        A line of text shown over the viewer (e.g. what the walk is and whether it is
        admissible).

    Returns
    -------
    Path
        The file written (about 1 MB for a few steps: the viewer JS is 0.85 MB). No server
        process is started and no browser is opened (see :mod:`walkbmi.viz.page`).

    Examples
    --------
    Three frames of a robot standing still:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.model import load_parameters
    >>> from walkbmi.viz import write_html
    >>> from walkbmi.viz.stick import standing_configuration
    >>> q = np.tile(standing_configuration(load_parameters()), (3, 1))
    >>> page = write_html(Path(tempfile.mkdtemp()) / "walk.html", None, np.arange(3) / 30, q)
    >>> "new MeshCat.Viewer(" in page.read_text()
    True
    """
    import meshcat

    vis = meshcat.Visualizer(window=StaticWindow())
    load_replay(vis, params, times, q_world, follow=follow, repetitions=repetitions)
    return write_page(path, vis, caption=caption)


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
        Passed to :func:`write_html` (``follow``, ``repetitions``, ``caption``).

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    One step of the gait's open-loop inputs:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.viz import replay_html
    >>> traj = hybrid.simulate(gait.x_start, gait.open_loop_controller(), n_steps=1)
    >>> page = replay_html(traj, Path(tempfile.mkdtemp()) / "walk.html", model=model)
    >>> page.name, "new MeshCat.Viewer(" in page.read_text()
    ('walk.html', True)
    """
    times, q_world = world_configurations(trajectory, fps=fps, model=model)
    return write_html(path, model, times, q_world, **kwargs)
