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
    """Phasing variable of a state or configuration: the torso's forward position ``q_y``.

    Parameters
    ----------
    x : array_like or casadi.SX or casadi.MX
        A 28-state ``(q, qd)`` or a 14-configuration ``q``.

    Returns
    -------
    float or casadi expression
        ``theta(x)`` in m, measured from the stance heel's touchdown point.

    Examples
    --------
    >>> from walkbmi.control import theta
    >>> round(float(theta(gait.x_start)), 4)  # hips behind the heel at the start of a step
    -0.1428
    """
    return x[THETA_INDEX]


def theta_rate(x):
    """The rate ``d theta / dt`` of a 28-state: the torso's forward velocity.

    Parameters
    ----------
    x : array_like or casadi.SX or casadi.MX
        A 28-state ``(q, qd)``.

    Returns
    -------
    float or casadi expression
        ``theta_dot`` in m/s (positive along a gait).

    Examples
    --------
    >>> from walkbmi.control import theta_rate
    >>> bool(theta_rate(gait.x_start) > 0)
    True
    """
    return x[N_Q + THETA_INDEX]
