"""Guards S_{i -> mu(i)} of the walking cycle, and the events that end a run (falls).

A :class:`Guard` is a scalar function of the state whose zero crossing in ``direction`` triggers
the transition. The defaults:

* ``1 -> 2`` toe strike: height of the stance toe midpoint reaches 0 going down;
* ``2 -> 3`` heel lift: a phasing-variable threshold, ``theta(x) = y_hip - y_stance_heel`` (how
  far the hips are ahead of the stance heel) reaches ``heel_lift_theta`` going up. The gait sets
  the threshold to the value at the end of its flat-foot phase;
* ``3 -> 1`` swing-heel strike: swing heel height reaches 0 going down.

Fall events (terminal, reported as a fall): torso origin below ``fall_height``; any swing foot
point more than ``penetration_tol`` below the ground other than the guard's own point; in
toe-roll, the lifted stance heel going below the ground. A phase that *starts* with one of these
already negative ends at once as a fall (a zero crossing alone would miss it).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from walkbmi.coordinates import IDX, N_Q


@dataclass
class Guard:
    """A switching surface ``{x : value(x) = 0}`` crossed in ``direction`` (+1 up, -1 down)."""

    name: str
    source: int
    target: int
    value: Callable
    direction: int


def toe_strike(model) -> Guard:
    def value(x):
        q = x[:N_Q]
        return 0.5 * (model.point("st_rt", q)[2] + model.point("st_lt", q)[2])
    return Guard("toe strike", 1, 2, value, -1)


def hip_ahead_of_heel(model, x) -> float:
    """Phasing variable of the default heel-lift guard: ``y_hip - y_stance_heel`` (m)."""
    q = x[:N_Q]
    return q[IDX["y"]] - model.point("st_h", q)[1]


def heel_lift(model, theta: float) -> Guard:
    return Guard("heel lift", 2, 3, lambda x: hip_ahead_of_heel(model, x) - theta, +1)


def swing_heel_strike(model) -> Guard:
    return Guard("swing-heel strike", 3, 1, lambda x: model.point("sw_h", x[:N_Q])[2], -1)


def fall_events(model, phase: int, fall_height: float, penetration_tol: float = 1e-4) -> list:
    """(name, value function) pairs that end a run when they cross zero going down."""
    events = [("torso below fall height", lambda x: x[IDX["z"]] - fall_height)]
    if phase == 3:  # the lifted stance heel rotates about the toe line and must stay up
        events.append(("stance heel st_h went through the ground",
                       lambda x: model.point("st_h", x[:N_Q])[2] + penetration_tol))
    for k in ("h", "rt", "lt"):
        if phase == 3 and k == "h":
            continue  # the swing heel is phase 3's guard
        events.append((f"swing point sw_{k} hit the ground",
                       lambda x, k=k: model.point(f"sw_{k}", x[:N_Q])[2] + penetration_tol))
    return events


def as_solve_ivp_event(fn, direction: int, terminal: bool = True):
    def event(_t, x):
        return float(fn(np.asarray(x)))
    event.terminal = terminal
    event.direction = direction
    return event
