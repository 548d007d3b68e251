"""Discrete transitions: inelastic impacts (5)-(6), the identity reset, and the relabeling.

Impact: ``D (qd+ - qd-) = J^T Lam``, ``J qd+ = 0`` with ``J`` the Jacobian of the contact rows
that come to rest, solved as ``Lam = -(J D^-1 J^T)^-1 J qd-`` and ``qd+ = qd- + D^-1 J^T Lam``
(``D^-1`` through the Cholesky factor of ``D``). Configurations do not jump.

Relabeling (after the swing-heel strike ``3 -> 1``): mirror the robot in the sagittal plane and
swap stance and swing legs (x, yaw, roll and both hip rolls change sign), then move the origin
in (x, y) to the new stance heel, so one step is one period of a period-one gait.

Each map is written once, as CasADi SX (:func:`impact_sx`, :func:`relabel_sx`); an
:class:`ImpactMap` builds ``Delta_{1->2}`` (toe strike: the whole stance foot stops) or
``Delta_{3->1}`` (swing-heel strike, then the relabeling) from them, and gives both the numeric
reset (compiled C: post-impact state, impulse, kinetic-energy loss, residual) and its Jacobian
(AD) for the variational equations.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction
from walkbmi.coordinates import IDX, MIRROR_SIGNS, N_Q, N_U, SWAP_LEGS
from walkbmi.hybrid.guards import Transition

#: an impact Jacobian whose singular values spread more than this is refused
SINGULAR_RATIO = 1e-9


def mirror_matrix() -> np.ndarray:
    """The orthogonal matrix ``S`` with ``q_mirrored = S q`` (sagittal mirror + leg swap).

    Returns
    -------
    numpy.ndarray (14, 14)
        A signed permutation: x, yaw, roll and both hip rolls change sign, and the stance and
        swing leg joints swap. ``S @ S = I``.

    Examples
    --------
    >>> from walkbmi.hybrid import mirror_matrix
    >>> S = mirror_matrix()
    >>> bool(np.array_equal(S @ S, np.eye(14))), int(np.trace(S))
    (True, 0)
    """
    S = np.zeros((N_Q, N_Q))
    S[np.arange(N_Q), SWAP_LEGS] = MIRROR_SIGNS  # hip-roll signs are equal for both legs
    return S


def mirror_input_matrix() -> np.ndarray:
    """The input map matching :func:`mirror_matrix`: ``u_mirrored = S_u u``."""
    return mirror_matrix()[N_Q - N_U:, N_Q - N_U:]


@dataclass
class ImpactResult:
    """Result of one impact: post-impact velocity, impulse and diagnostics.

    Parameters
    ----------
    qd_plus : numpy.ndarray (14,)
        Post-impact velocity.
    impulse : numpy.ndarray (k,)
        The contact impulse ``Lam`` (N s) of the rows that come to rest.
    kinetic_energy_loss : float
        ``KE(qd-) - KE(qd+)`` (J), >= 0 for an inelastic impact.
    residual : float
        ``max |J qd+|`` (m/s): how well the contact rows are at rest afterwards.

    Examples
    --------
    >>> x_plus, res = hybrid.impacts[1](orbit.x_star)
    >>> res.impulse.shape, round(res.kinetic_energy_loss, 3), res.residual < 1e-12
    ((6,), 1.132, True)
    """

    qd_plus: np.ndarray
    impulse: np.ndarray
    kinetic_energy_loss: float
    residual: float  # max |J qd+|


def impact_sx(D, J, qd_minus):
    """The impact (5)-(6) as CasADi expressions: ``(qd+, Lam, kinetic-energy loss)``.

    Parameters
    ----------
    D : casadi.SX
        Mass matrix (14x14, symmetric positive definite).
    J : casadi.SX
        Jacobian (k x 14) of the contact rows that come to rest.
    qd_minus : casadi.SX
        Pre-impact velocity (14).

    Returns
    -------
    tuple of casadi.SX
        Post-impact velocity (14), impulse ``Lam`` (k), ``KE(qd-) - KE(qd+)`` (scalar).
    """
    R = ca.chol(D)  # upper triangular, R^T R = D
    DinvJT = ca.solve(R, ca.solve(R.T, J.T))
    Rk = ca.chol(J @ DinvJT)  # the k x k contact mass is symmetric positive definite too
    lam = -ca.solve(Rk, ca.solve(Rk.T, J @ qd_minus))
    qd_plus = qd_minus + DinvJT @ lam
    ke_loss = 0.5 * (ca.dot(qd_minus, D @ qd_minus) - ca.dot(qd_plus, D @ qd_plus))
    return qd_plus, lam, ke_loss


def relabel_sx(model, x):
    """The relabeling as CasADi expressions: mirror + swap legs, then the new stance heel at the
    (x, y) origin. ``x`` is an SX (or MX) state (28)."""
    S = ca.DM(mirror_matrix())
    q, qd = S @ x[:N_Q], S @ x[N_Q:]
    heel = ca.Function("heel", [model.q_sx], [model.sx("p_st_h")])(q)
    shift = np.zeros((N_Q, 2))
    shift[IDX["x"], 0] = shift[IDX["y"], 1] = 1.0
    return ca.vertcat(q - ca.DM(shift) @ heel[:2], qd)


def _check_rank(J) -> None:
    s = np.linalg.svd(J, compute_uv=False)
    if s[-1] / s[0] < SINGULAR_RATIO:
        from walkbmi.hybrid.domains import SingularConstraintError

        raise SingularConstraintError(f"impact Jacobian is singular (sigma ratio {s[-1]/s[0]:.2e})")


def _result(J, qd_plus, lam, ke_loss) -> ImpactResult:
    return ImpactResult(qd_plus, lam, float(np.asarray(ke_loss).item()),
                        float(np.max(np.abs(J @ qd_plus))))


_GENERIC = {}


def impact(model, q, qd_minus, J) -> ImpactResult:
    """Inelastic impact (5)-(6) at ``(q, qd_minus)`` for contact rows with numeric Jacobian ``J``.

    Parameters
    ----------
    model : BipedModel
    q, qd_minus : array_like (14,)
        Configuration and pre-impact velocity.
    J : array_like (k, 14)
        Jacobian of the contact rows that come to rest.

    Returns
    -------
    ImpactResult

    Raises
    ------
    walkbmi.hybrid.domains.SingularConstraintError
        If ``J`` is (numerically) rank deficient.

    Examples
    --------
    The toe strike of the orbit: the flat-foot rows (stance heel and foot rotation) stop,
    as in the hybrid model's reset ``Delta_{1->2}``.

    >>> from walkbmi.hybrid import impact
    >>> x = orbit.x_star
    >>> J, _ = hybrid.domains[2].jacobian(x[:14])
    >>> res = impact(model, x[:14], x[14:], J)
    >>> bool(np.allclose(res.qd_plus, hybrid.reset(1, x)[0][14:])), res.residual < 1e-12
    (True, True)
    """
    J = np.atleast_2d(np.asarray(J, dtype=float))
    _check_rank(J)
    k = J.shape[0]
    if k not in _GENERIC:
        D_, J_, v_ = ca.SX.sym("D", N_Q, N_Q), ca.SX.sym("J", k, N_Q), ca.SX.sym("qd", N_Q)
        _GENERIC[k] = ca.Function(f"impact{k}", [D_, J_, v_], list(impact_sx(D_, J_, v_)))
    qd_plus, lam, ke = (np.asarray(o).ravel()
                        for o in _GENERIC[k](model.mass_matrix(q), J, qd_minus))
    return _result(J, qd_plus, lam, ke)


@dataclass
class ImpactMap(Transition):
    """A reset ``Delta_{source -> target}``: the impact of the contact rows ``contact_jacobian``
    comes to rest, then (``relabel=True``) the relabeling.

    Parameters
    ----------
    name : str
    source, target : int
    model : BipedModel
    contact_jacobian : casadi.SX
        ``J(q)`` (k x 14) in ``model.q_sx``.
    relabel : bool
        Apply the relabeling (:func:`relabel_sx`) after the impact.

    Examples
    --------
    Calling the map gives the post-reset state and the :class:`ImpactResult`; configurations
    do not jump at an impact without relabeling:

    >>> delta = hybrid.impacts[1]                     # Delta_{1->2}, the toe strike
    >>> x_plus, res = delta(orbit.x_star)
    >>> bool(np.array_equal(x_plus[:14], orbit.x_star[:14])), delta.relabel
    (True, False)
    """

    contact_jacobian: ca.SX = field(repr=False)
    relabel: bool

    @cached_property
    def _x(self):
        return ca.vertcat(self.model.q_sx, self.model.qd_sx)

    @cached_property
    def _expr(self):
        """(x+, qd+, Lam, KE loss, J) as SX of the pre-impact state."""
        m = self.model
        J = self.contact_jacobian
        qd_plus, lam, ke = impact_sx(m.sx("D"), J, m.qd_sx)
        x_plus = ca.vertcat(m.q_sx, qd_plus)
        if self.relabel:
            x_plus = relabel_sx(m, x_plus)
        return x_plus, qd_plus, lam, ke, J

    @cached_property
    def _fn(self) -> CompiledFunction:
        m = self.model
        cache = m.__dict__.setdefault("_impact_functions", {})
        key = (self.name, self.relabel)
        if key not in cache:
            fn = ca.Function(f"reset{self.source}{self.target}_{m.hash}", [self._x],
                             [ca.densify(e) for e in self._expr])  # the fast, dense path
            cache[key] = CompiledFunction(fn, compile=m._compile)
        return cache[key]

    def sx(self, x):
        """``Delta(x)`` at the SX (or MX) state ``x``.

        Parameters
        ----------
        x : casadi.SX or casadi.MX (28,)
            Pre-impact state.

        Returns
        -------
        casadi.SX or casadi.MX (28,)
            Post-reset state.

        Examples
        --------
        >>> import casadi as ca
        >>> hybrid.impacts[3].sx(ca.SX.sym("x", 28)).shape
        (28, 1)
        """
        return ca.Function("delta", [self._x], [self._expr[0]])(x)

    def __call__(self, x) -> tuple[np.ndarray, ImpactResult]:
        """The post-reset state and the :class:`ImpactResult` at the pre-impact state ``x``.

        Raises
        ------
        walkbmi.hybrid.domains.SingularConstraintError
            If the impact Jacobian is (numerically) rank deficient at ``x``.
        """
        x_plus, qd_plus, lam, ke, J = self._fn(np.asarray(x, dtype=float))
        _check_rank(J)
        return x_plus, _result(J, qd_plus, lam, ke)

    @cached_property
    def _jac(self) -> ca.Function:
        return ca.Function(f"dDelta{self.source}{self.target}", [self._x],
                           [ca.jacobian(self._expr[0], self._x)])

    def jacobian(self, x) -> np.ndarray:
        """``d Delta / dx`` (28x28) at ``x`` by AD (CasADi's VM; used once per orbit).

        Parameters
        ----------
        x : array_like (28,)
            Pre-impact state.

        Returns
        -------
        numpy.ndarray (28, 28)

        Examples
        --------
        Without relabeling the configuration block is the identity:

        >>> D = hybrid.impacts[1].jacobian(orbit.x_star)
        >>> D.shape, bool(np.allclose(D[:14, :14], np.eye(14)))
        ((28, 28), True)
        """
        return np.array(self._jac(np.asarray(x, dtype=float)))


def toe_strike_impact(model, domains) -> ImpactMap:
    """``Delta_{1->2}``: the whole stance foot (the flat-foot rows of ``domains[2]``) stops.

    Parameters
    ----------
    model : BipedModel
    domains : dict
        The domains of :func:`walkbmi.hybrid.domains.walking_domains`.

    Returns
    -------
    ImpactMap

    Examples
    --------
    >>> from walkbmi.hybrid.impacts import toe_strike_impact
    >>> delta = toe_strike_impact(model, hybrid.domains)
    >>> delta.name, (delta.source, delta.target), delta.contact_jacobian.shape
    ('toe strike', (1, 2), (6, 14))
    """
    return ImpactMap("toe strike", 1, 2, model, domains[2].sx_jacobian()[0], relabel=False)


def heel_strike_impact(model) -> ImpactMap:
    """``Delta_{3->1}``: the swing heel stops, then the legs are relabeled.

    Parameters
    ----------
    model : BipedModel

    Returns
    -------
    ImpactMap

    Examples
    --------
    >>> from walkbmi.hybrid.impacts import heel_strike_impact
    >>> delta = heel_strike_impact(model)
    >>> delta.name, (delta.source, delta.target), delta.relabel
    ('swing-heel strike', (3, 1), True)
    """
    return ImpactMap("swing-heel strike", 3, 1, model, model.sx("J_sw_h"), relabel=True)


def relabel(model, x) -> np.ndarray:
    """Mirror + swap legs, then put the new stance heel at the (x, y) origin (numeric
    :func:`relabel_sx`).

    Parameters
    ----------
    model : BipedModel
    x : array_like (28,)

    Returns
    -------
    numpy.ndarray (28,)
        The relabeled state: the old swing leg is the new stance leg.

    Examples
    --------
    >>> from walkbmi.hybrid import relabel
    >>> x = relabel(model, orbit.x_star)
    >>> bool(np.allclose(model.point("st_h", x[:14])[:2], 0.0))
    True
    """
    cache = model.__dict__.setdefault("_impact_functions", {})
    if "relabel" not in cache:
        xs = ca.vertcat(model.q_sx, model.qd_sx)
        fn = ca.Function(f"relabel_{model.hash}", [xs], [ca.densify(relabel_sx(model, xs))])
        cache["relabel"] = CompiledFunction(fn, compile=model._compile)
    return cache["relabel"](np.asarray(x, dtype=float))[0]
