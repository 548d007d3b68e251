"""A simulated walk back in one world frame: undo the stance/swing relabeling of every step.

The simulator works in *relabeled* coordinates: the stance leg is always the model's ``st_`` leg
and every step starts with the stance heel at the (x, y) origin (:func:`walkbmi.hybrid.impacts.relabel`).
Here the steps are put back in physical labels and chained: odd steps are mirrored back with
``S`` (:func:`walkbmi.hybrid.impacts.mirror_matrix`, ``S @ S = I``), so the model's ``st_`` leg
is the same physical leg throughout (the stance leg of even steps, the swing leg of odd ones),
and each step is shifted in (x, y) so that its stance heel lands where the previous step's swing
heel struck. The result is one robot walking forward with alternating legs (for the replay)::

    segs = world_segments(traj, model)                     # per segment, no resampling
    times, q_world = world_configurations(traj, fps=30.0)  # uniform frames
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from walkbmi.coordinates import IDX, N_Q
from walkbmi.hybrid.impacts import mirror_matrix
from walkbmi.model.kinematics import parameter_values, point_position


class WorldSegment(NamedTuple):
    """One phase visit in physical labels: phase, step, times (N,), configurations (N, 14)."""

    phase: int
    step: int
    t: np.ndarray
    q: np.ndarray


def _segments(trajectory):
    """The segments of a Trajectory, or the segments themselves."""
    return list(getattr(trajectory, "segments", trajectory))


def world_segments(trajectory, model=None) -> list[WorldSegment]:
    """Undo the relabeling of every segment of a simulated walk (no resampling).

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory or list of Segment
        A simulated walk (relabeled coordinates), or its segments (each with ``phase``,
        ``step``, ``t`` (N,) and ``x`` (N, 28)).
    model : BipedModel or BipedParameters or dict, optional
        The model the walk was simulated with (default: the packaged parameters); only its
        contact-point geometry is used, to chain the steps.

    Returns
    -------
    list of WorldSegment
        ``(phase, step, t, q)`` per segment, physical configurations (N, 14).

    Examples
    --------
    Two one-sample "steps" at the same relabeled state: the second is mirrored back (x, yaw,
    roll and hip rolls change sign, legs swap) and shifted so its stance heel is where the
    first step's swing heel was.

    >>> from walkbmi.coordinates import IDX
    >>> from walkbmi.hybrid import Segment, world_segments
    >>> x = np.zeros(28)
    >>> x[IDX["x"]], x[IDX["st_hip_pitch"]] = 0.01, 0.3
    >>> steps = [Segment(3, k, np.array([k, k + 0.5]), np.array([x, x]), None, None)
    ...          for k in (0, 1)]
    >>> segs = world_segments(steps)
    >>> [(s.phase, s.step) for s in segs]
    [(3, 0), (3, 1)]
    >>> bool(segs[1].q[0, IDX["sw_hip_pitch"]] == 0.3)   # the same physical leg
    True
    """
    p = parameter_values(model)
    S = mirror_matrix()
    xy = [IDX["x"], IDX["y"]]
    segments = _segments(trajectory)
    out = []
    step, offset, q_end = None, np.zeros(2), None
    k0 = segments[0].step if segments else 0
    for seg in segments:
        k = seg.step - k0
        M = S if k % 2 else np.eye(N_Q)  # S @ S = I: even steps are in physical labels
        q = seg.x[:, :N_Q] @ M.T
        if seg.step != step and q_end is not None:
            # The new stance heel lands where the old swing heel struck: in physical labels
            # the old swing leg of step k-1 is the new stance leg of step k.
            new_stance = "sw_h" if k % 2 else "st_h"
            offset = (point_position(p, new_stance, q_end)
                      - point_position(p, new_stance, q[0]))[:2]
        step = seg.step
        q[:, xy] += offset
        out.append(WorldSegment(seg.phase, seg.step, np.asarray(seg.t, dtype=float), q))
        q_end = q[-1]
    return out


def world_configurations(trajectory, fps: float = 30.0, model=None):
    """Physical-world configurations of a simulated walk, resampled uniformly in time.

    Parameters
    ----------
    trajectory : walkbmi.hybrid.simulator.Trajectory or list of Segment
        Output of :meth:`HybridModel.simulate` or of the rollout (global segment times).
    fps : float
        Frames per second of the resampling.
    model : BipedModel or BipedParameters or dict, optional
        The model of the simulation (default: the packaged parameters).

    Returns
    -------
    times : ndarray (F,)
        ``t_start + k / fps`` up to the end of the walk.
    q_world : ndarray (F, 14)
        Configurations in the physical world (:func:`world_segments`), linearly interpolated
        in a segment.

    Raises
    ------
    ValueError
        If ``fps`` is not positive or no segment has a positive duration.

    Examples
    --------
    >>> from walkbmi.coordinates import IDX
    >>> from walkbmi.hybrid import Segment, world_configurations
    >>> x = np.zeros((2, 28))
    >>> x[:, IDX["y"]] = [0.0, 0.1]       # the torso moves 0.1 m forward in 0.1 s
    >>> times, q = world_configurations([Segment(1, 0, np.array([0.0, 0.1]), x, None, None)])
    >>> times.size, round(float(q[1, IDX["y"]]), 6)
    (4, 0.033333)
    """
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    segs = [s for s in world_segments(trajectory, model) if s.t[-1] > s.t[0]]
    if not segs:
        raise ValueError("trajectory has no segment of positive duration")
    t0, t1 = segs[0].t[0], segs[-1].t[-1]
    times = t0 + np.arange(int(np.floor((t1 - t0) * fps + 1e-9)) + 1) / fps
    q_world = np.empty((times.size, N_Q))
    # Segment i owns [t_i0, t_i1); the last one also its end point. A zero-length phase visit
    # (e.g. a walk started on the section) owns nothing and is skipped above.
    ends = np.array([s.t[-1] for s in segs])
    which = np.minimum(np.searchsorted(ends, times, side="right"), len(segs) - 1)
    for i, seg in enumerate(segs):
        sel = which == i
        if np.any(sel):
            q_world[sel] = np.column_stack([np.interp(times[sel], seg.t, seg.q[:, j])
                                            for j in range(N_Q)])
    return times, q_world
