"""Guards S_{i -> mu(i)} of the walking cycle, and the events that end a run (falls).

Each guard is written once, as a CasADi SX expression in the state ``x = (q, qd)`` built from the
model's SX foot points: ``value(x) = surface(x) - threshold``, crossed in ``direction``. The
threshold is a named field, not part of the expression, so it can change (per step, per gait)
without rebuilding anything. From that one expression come

* the numeric value (:meth:`Guard.value`, compiled C: the reference simulator's solve_ivp event),
* its gradient (:meth:`Guard.gradient`, by AD: the saltation matrix of the variational equations),
* the SX value at any SX state (:meth:`Guard.sx`: embedded in the compiled rollout stepper).

The defaults:

* ``1 -> 2`` toe strike: height of the stance toe midpoint reaches the ground height (0) going
  down;
* ``2 -> 3`` heel lift: the phasing variable ``theta(x) = y_hip - y_stance_heel`` (how far the
  hips are ahead of the stance heel, :func:`hip_ahead_of_heel`) reaches ``threshold`` going up.
  The gait sets the threshold to the value at the end of its flat-foot phase;
* ``3 -> 1`` swing-heel strike: swing heel height reaches the ground height (0) going down.

Fall events (:class:`FallMargins`, terminal, reported as a fall): torso origin below
``fall_height``; any swing foot point more than ``penetration_tol`` below the ground other than
the guard's own point; in toe-roll, the lifted stance heel going below the ground. One SX vector
with names serves both simulators. A phase that *starts* with one of these already negative ends
at once as a fall (a zero crossing alone would miss it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction
from walkbmi.coordinates import IDX
from walkbmi.hybrid.admissibility import GROUND_TOL


#: a state this close (m) to a guard's surface is on it: a phase that starts there (a walk from
#: the section state x*) ends at once, whatever the round-off sign of the value
ON_GUARD_TOL = 1e-12


def _state_sx(model) -> ca.SX:
    return ca.vertcat(model.q_sx, model.qd_sx)


def _compiled(model, name: str, expr) -> CompiledFunction:
    """``x -> (expr, d expr / dx)`` compiled once per model and expression (cached on the
    model, so the many HybridModels of one model share it)."""
    cache = model.__dict__.setdefault("_guard_functions", {})
    key = (name, str(expr))
    if key not in cache:
        x = _state_sx(model)
        # dense outputs: CompiledFunction's fast path (sparse ones go through casadi.DM)
        fn = ca.Function(f"{name}_{model.hash}", [x],
                         [ca.densify(expr), ca.densify(ca.jacobian(expr, x))])
        cache[key] = CompiledFunction(fn, compile=model._compile)
    return cache[key]


def _as_function_of(model, expr, x) -> ca.SX:
    """``expr`` (SX in the model's state symbols) evaluated at the SX or MX state ``x``."""
    return ca.Function("subst", [_state_sx(model)], [expr])(x)


@dataclass
class Transition:
    """An edge ``source -> target`` of the hybrid model's graph, named by what happens there;
    a :class:`Guard` (its surface) or an :class:`walkbmi.hybrid.impacts.ImpactMap` (its reset)."""

    name: str
    source: int
    target: int
    model: object = field(repr=False)


@dataclass
class Guard(Transition):
    """A switching surface ``{x : surface(x) - threshold = 0}`` crossed in ``direction``.

    Parameters
    ----------
    name : str
        What happens at the crossing (``"toe strike"``, ...).
    source, target : int
        The transition ``source -> target`` it triggers.
    model : BipedModel
    direction : int
        +1 (value increasing) or -1 (decreasing) at the crossing.
    surface : casadi.SX
        Scalar SX in ``(model.q_sx, model.qd_sx)``: a height (m) or the phasing variable.
    threshold : float
        The surface's level at the guard: ground height for the strikes, theta for heel lift.

    Examples
    --------
    The hybrid model's heel-lift guard, at the orbit's section state (the hips 7.4 cm behind
    the stance heel, below its threshold: not crossed yet):

    >>> g = hybrid.guards[2]
    >>> g.name, (g.source, g.target), g.direction, g.threshold
    ('heel lift', (2, 3), 1, 0.05)
    >>> round(g.measure(orbit.x_star), 4), round(g.value(orbit.x_star), 4)
    (-0.0345, -0.0845)
    """

    direction: int
    surface: ca.SX = field(repr=False)
    threshold: float

    @cached_property
    def _fn(self) -> CompiledFunction:
        return _compiled(self.model, f"guard_{self.name.replace(' ', '_').replace('-', '_')}",
                         self.surface)

    def measure(self, x) -> float:
        """``surface(x)``: the guard's quantity at ``x`` (without the threshold).

        Parameters
        ----------
        x : array_like (28,)

        Returns
        -------
        float
            A height (m) or the phasing variable (m).

        Examples
        --------
        >>> round(hybrid.guards[3].measure(orbit.x_star), 4)   # swing heel height (m)
        0.0698
        """
        return float(self._fn(x)[0][0])

    def value(self, x) -> float:
        """``surface(x) - threshold``; the guard is crossed where this changes sign.

        Parameters
        ----------
        x : array_like (28,)

        Returns
        -------
        float

        Examples
        --------
        The section state is on the toe-strike guard:

        >>> abs(hybrid.guards[1].value(orbit.x_star)) < 1e-12
        True
        """
        return self.measure(x) - self.threshold

    def gradient(self, x) -> np.ndarray:
        """``d value / dx`` (28,), by AD of the same expression.

        Parameters
        ----------
        x : array_like (28,)

        Returns
        -------
        numpy.ndarray (28,)

        Examples
        --------
        A height guard depends on the configuration only; its z entry is 1:

        >>> grad = hybrid.guards[1].gradient(orbit.x_star)
        >>> grad.shape, float(grad[2]), bool(np.all(grad[14:] == 0))
        ((28,), 1.0, True)
        """
        return self._fn(x)[1].ravel()

    def measure_sx(self, x) -> ca.SX:
        """``measure`` at the SX (or MX) state ``x``: the surface without the threshold, for
        compiled code that every threshold (every gait's heel-lift theta) shares.

        Parameters
        ----------
        x : casadi.SX or casadi.MX (28,)

        Returns
        -------
        casadi.SX or casadi.MX
            The scalar ``surface(x)``.

        Examples
        --------
        >>> import casadi as ca
        >>> x = ca.MX.sym("x", 28)
        >>> f = ca.Function("s", [x], [hybrid.guards[2].measure_sx(x)])
        >>> bool(np.isclose(float(f(orbit.x_star)), hybrid.guards[2].measure(orbit.x_star)))
        True
        """
        return _as_function_of(self.model, self.surface, x)

    def sx(self, x) -> ca.SX:
        """``value`` at the SX (or MX) state ``x`` (the same expression, for compiled code).

        Parameters
        ----------
        x : casadi.SX or casadi.MX (28,)

        Returns
        -------
        casadi.SX or casadi.MX
            The scalar ``surface(x) - threshold``.

        Examples
        --------
        >>> import casadi as ca
        >>> x = ca.MX.sym("x", 28)
        >>> f = ca.Function("g", [x], [hybrid.guards[3].sx(x)])
        >>> bool(np.isclose(float(f(orbit.x_star)), hybrid.guards[3].value(orbit.x_star)))
        True
        """
        return self.measure_sx(x) - self.threshold


def _point_sx(model, name: str) -> ca.SX:
    return model.sx(f"p_{name}")


def toe_strike(model, ground_height: float = 0.0) -> Guard:
    """``1 -> 2``: the stance toe midpoint reaches ``ground_height`` going down.

    Parameters
    ----------
    model : BipedModel
    ground_height : float
        Height (m) of the ground, the guard's threshold.

    Returns
    -------
    Guard

    Examples
    --------
    >>> from walkbmi.hybrid.guards import toe_strike
    >>> g = toe_strike(model)
    >>> g.name, g.direction, abs(g.value(orbit.x_star)) < 1e-12
    ('toe strike', -1, True)
    """
    z = 0.5 * (_point_sx(model, "st_rt")[2] + _point_sx(model, "st_lt")[2])
    return Guard("toe strike", 1, 2, model, -1, z, float(ground_height))


def _theta_sx(model) -> ca.SX:
    return model.q_sx[IDX["y"]] - _point_sx(model, "st_h")[1]


def heel_lift(model, theta: float) -> Guard:
    """``2 -> 3``: the phasing variable ``y_hip - y_stance_heel`` reaches ``theta`` going up.

    Parameters
    ----------
    model : BipedModel
    theta : float
        The threshold (m of hip lead over the stance heel).

    Returns
    -------
    Guard

    Examples
    --------
    >>> from walkbmi.hybrid.guards import heel_lift
    >>> g = heel_lift(model, 0.2)
    >>> g.name, g.direction, round(g.value(orbit.x_star), 4)
    ('heel lift', 1, -0.2345)
    """
    return Guard("heel lift", 2, 3, model, +1, _theta_sx(model), float(theta))


def swing_heel_strike(model, ground_height: float = 0.0) -> Guard:
    """``3 -> 1``: the swing heel reaches ``ground_height`` going down.

    Parameters
    ----------
    model : BipedModel
    ground_height : float
        Height (m) of the ground, the guard's threshold.

    Returns
    -------
    Guard

    Examples
    --------
    >>> from walkbmi.hybrid.guards import swing_heel_strike
    >>> g = swing_heel_strike(model, ground_height=0.01)
    >>> g.name, g.direction, round(g.value(orbit.x_star), 4)
    ('swing-heel strike', -1, 0.0598)
    """
    return Guard("swing-heel strike", 3, 1, model, -1, _point_sx(model, "sw_h")[2],
                 float(ground_height))


def hip_ahead_of_heel(model, x) -> float:
    """Phasing variable of the heel-lift guard: ``y_hip - y_stance_heel`` (m).

    This is the heel-lift guard's surface; its value at the end of a gait's flat-foot phase is
    the guard's ``threshold``.

    Parameters
    ----------
    model : BipedModel
    x : array_like (28,)

    Returns
    -------
    float

    Examples
    --------
    >>> from walkbmi.hybrid.guards import hip_ahead_of_heel
    >>> round(hip_ahead_of_heel(model, orbit.x_star), 4)     # at toe strike: hips behind
    -0.0345
    """
    guard = model.__dict__.get("_theta_guard")
    if guard is None:  # built once per model: controllers call this at every rhs evaluation
        guard = model.__dict__["_theta_guard"] = heel_lift(model, 0.0)
    return guard.measure(np.asarray(x, dtype=float))


@dataclass
class FallMargins:
    """The fall events of one phase as one SX vector; a fall when an entry goes negative.

    Parameters
    ----------
    phase : int
    names : tuple of str
        What each entry's crossing means (the reported reason).
    expr : casadi.SX
        The margins (len(names),) as SX in ``(model.q_sx, model.qd_sx)``.
    model : BipedModel

    Examples
    --------
    >>> fm = hybrid.fall_margins[1]
    >>> fm.names[:2]
    ('torso below fall height', 'swing point sw_h hit the ground')
    >>> print(fm.first_negative(orbit.x_star))
    None
    """

    phase: int
    names: tuple
    expr: ca.SX = field(repr=False)
    model: object = field(repr=False)

    @cached_property
    def _fn(self) -> CompiledFunction:
        return _compiled(self.model, f"fall_margins_{self.phase}", self.expr)

    def values(self, x) -> np.ndarray:
        """The margins at ``x`` (len(names),).

        Parameters
        ----------
        x : array_like (28,)

        Returns
        -------
        numpy.ndarray (len(names),)
            Heights (m) above the fall levels; negative is a fall.

        Examples
        --------
        >>> v = hybrid.fall_margins[1].values(orbit.x_star)
        >>> v.shape, bool(np.all(v > 0))
        ((4,), True)
        """
        return self._fn(x)[0].ravel()

    def sx(self, x) -> ca.SX:
        """The margins at the SX (or MX) state ``x``.

        Parameters
        ----------
        x : casadi.SX or casadi.MX (28,)

        Returns
        -------
        casadi.SX or casadi.MX (len(names),)

        Examples
        --------
        >>> import casadi as ca
        >>> hybrid.fall_margins[3].sx(ca.SX.sym("x", 28)).shape
        (4, 1)
        """
        return _as_function_of(self.model, self.expr, x)

    def first_negative(self, x) -> str | None:
        """The name of the first negative margin at ``x`` (None if none is).

        Parameters
        ----------
        x : array_like (28,)

        Returns
        -------
        str or None

        Examples
        --------
        >>> x = orbit.x_star.copy()
        >>> x[2] = 0.3                          # torso origin 30 cm above the ground
        >>> hybrid.fall_margins[1].first_negative(x)
        'torso below fall height'
        """
        v = self.values(x)
        bad = np.flatnonzero(v < 0)
        return self.names[bad[0]] if bad.size else None


def fall_margins(model, phase: int, fall_height: float,
                 penetration_tol: float = GROUND_TOL) -> FallMargins:
    """The fall events of ``phase`` (see the module docstring) as a :class:`FallMargins`.

    Parameters
    ----------
    model : BipedModel
    phase : int
        1, 2 or 3; in toe-roll (3) the lifted stance heel must stay up and the swing heel is the
        guard's own point, not a fall.
    fall_height : float
        Torso-origin height (m) below which the robot has fallen.
    penetration_tol : float
        How far (m) a foot point may go below the ground before it counts (the sole's
        compliance, :data:`walkbmi.hybrid.admissibility.GROUND_TOL`).

    Returns
    -------
    FallMargins

    Examples
    --------
    >>> from walkbmi.hybrid.guards import fall_margins
    >>> fall_margins(model, 3, fall_height=0.5).names
    ('torso below fall height', 'stance heel st_h went through the ground',
     'swing point sw_rt hit the ground', 'swing point sw_lt hit the ground')
    """
    names = ["torso below fall height"]
    out = [model.q_sx[IDX["z"]] - fall_height]
    if phase == 3:  # the lifted stance heel rotates about the toe line and must stay up
        names.append("stance heel st_h went through the ground")
        out.append(_point_sx(model, "st_h")[2] + penetration_tol)
    for k in ("h", "rt", "lt"):
        if phase == 3 and k == "h":
            continue  # the swing heel is phase 3's guard
        names.append(f"swing point sw_{k} hit the ground")
        out.append(_point_sx(model, f"sw_{k}")[2] + penetration_tol)
    return FallMargins(phase, tuple(names), ca.vertcat(*out), model)


def as_solve_ivp_event(fn, direction: int, terminal: bool = True):
    """``fn(x)`` as a solve_ivp event ``event(t, x)`` with ``terminal`` and ``direction``."""
    def event(_t, x):
        return float(fn(np.asarray(x)))
    event.terminal = terminal
    event.direction = direction
    return event
