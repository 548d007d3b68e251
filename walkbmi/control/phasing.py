"""The phasing variable theta_i(x) of Assumption 2.

theta(x) = q_y, the forward (walking-direction) position of the torso frame. The world origin is
moved to the stance heel at every relabeling, so in all three phases theta measures how far the
hips have travelled past the stance heel's touchdown point; it is independent of the controller
parameters xi, depends on the configuration only, and increases strictly along the gait (the
forward velocity stays positive). The same function serves all three phases.
"""
from __future__ import annotations

from walkbmi.coordinates import IDX, N_Q

THETA_INDEX = IDX["y"]


def theta(x):
    """Phasing variable of a state (numpy, CasADi SX/MX alike) or configuration."""
    return x[THETA_INDEX]


def theta_rate(x):
    """d theta / dt of a 28-state."""
    return x[N_Q + THETA_INDEX]
