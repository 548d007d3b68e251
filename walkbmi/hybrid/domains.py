"""Continuous-time phases (domains) of the multi-contact walking cycle, equations (2)-(4).

A :class:`Domain` is data: the contact rows it holds fixed, its guard and its next domain. From
the rows it builds, with CasADi, the constrained dynamics (4)

    D qdd + C qd + G = B u + J^T lam,      J qdd + dJ/dt qd = 0,

solved as ``lam = (J D^-1 J^T)^-1 (J D^-1 (C qd + G - B u) - dJ/dt qd)`` and
``qdd = D^-1 (B u - C qd - G + J^T lam)``, the input-affine form ``xdot = f(x) + g(x) u``, and
compiled numeric functions.

Phases of one step (n_q = 14, m = 8). The transitions are 1 -> 2 toe strike (impact),
2 -> 3 heel lift (identity reset) and 3 -> 1 swing-heel strike (impact, then the relabeling:
sagittal mirror, stance/swing swap, re-origin at the new stance heel), so one step is one period:

1. heel-roll: stance heel point fixed (3 rows; underactuated by 3, dim X1 = 22);
2. flat-foot: stance heel point and stance foot orientation fixed (6 rows: heel velocity and the
   foot's world angular velocity; fully actuated, since n_q = m + 6; dim X2 = 16);
3. toe-roll: both stance toe points fixed. The 6 point rows have rank 5 (the toe distance is
   rigid); we keep the right toe's (x, y, z) and the left toe's (y, z), independent while the
   toe line is not parallel to the walking direction, i.e. for any foot yaw away from +-90 deg
   (underactuated by 1, dim X3 = 18).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction, compile_all
from walkbmi.coordinates import N_Q, N_U


class SingularConstraintError(RuntimeError):
    """A constraint Jacobian lost rank: the contact set of a phase is degenerate here.

    Raised by :meth:`Domain.check_rank` (and so :meth:`Domain.check_state`) and by the impact
    maps of :mod:`walkbmi.hybrid.impacts` when their contact Jacobian is rank deficient.

    Examples
    --------
    >>> from walkbmi.hybrid.domains import SingularConstraintError
    >>> from walkbmi.hybrid.impacts import impact
    >>> J = np.zeros((2, 14))
    >>> J[0, 0] = J[1, 0] = 1.0           # two equal rows: rank 1
    >>> try:
    ...     impact(model, np.zeros(14), np.zeros(14), J)
    ... except SingularConstraintError as err:
    ...     print(str(err)[:29])
    impact Jacobian is singular (
    """


class PhaseStateError(ValueError):
    """A state does not belong to a phase (constraints violated, or not finite).

    Raised by :meth:`Domain.check_state`, so by both simulators for a start state off the
    start phase's manifold.

    Examples
    --------
    >>> from walkbmi.hybrid.domains import PhaseStateError
    >>> try:
    ...     hybrid.domains[1].check_state(np.zeros(27))
    ... except PhaseStateError as err:
    ...     print(err)
    phase 1 (heel-roll): state must have shape (28,), got (27,)
    """


@dataclass(frozen=True)
class ContactRows:
    """Rows of one contact kinematic quantity held fixed by a domain.

    ``quantity`` is a point name (``st_h``, ``st_rt``, ...) for a position constraint, or
    ``st_foot_rotation`` for the stance foot's world angular velocity.
    """

    quantity: str
    rows: tuple = (0, 1, 2)

    def jacobian_names(self):
        if self.quantity.endswith("_rotation"):
            leg = self.quantity.split("_")[0]
            return f"Jw_{leg}_foot", f"dJwdq_{leg}_foot"
        return f"J_{self.quantity}", f"dJdq_{self.quantity}"


@dataclass
class Domain:
    """One continuous-time phase of the hybrid model.

    A domain is data (its contact rows); the constrained dynamics (4), its input-affine form and
    their compiled functions are built from those rows on first use.

    Parameters
    ----------
    index : int
        1, 2 or 3 (the vertex of the paper's cycle).
    name : str
        ``"heel-roll"``, ``"flat-foot"`` or ``"toe-roll"``.
    contacts : tuple of ContactRows
        The rows of ``J_i``.
    model : BipedModel
        The model whose SX expressions and compiled functions the domain uses.

    Examples
    --------
    >>> d = hybrid.domains[1]
    >>> d.index, d.name, d.n_constraints, d.state_dim
    (1, 'heel-roll', 3, 22)
    >>> [hybrid.domains[i].state_dim for i in (1, 2, 3)]
    [22, 16, 18]
    """

    index: int
    name: str
    contacts: tuple
    model: object = field(repr=False)

    # -- symbolic ------------------------------------------------------------------------------
    @cached_property
    def n_constraints(self) -> int:
        """Number of rows of ``J_i`` (= its rank on the domain)."""
        return sum(len(c.rows) for c in self.contacts)

    @property
    def state_dim(self) -> int:
        """``dim X_i = 2 (n_q - rank J_i)`` (22, 16, 18 for phases 1, 2, 3)."""
        return 2 * (N_Q - self.n_constraints)

    @cached_property
    def _sx(self):
        m = self.model
        J = ca.vertcat(*[m.sx(c.jacobian_names()[0])[list(c.rows), :] for c in self.contacts])
        dJ = ca.vertcat(*[m.sx(c.jacobian_names()[1])[list(c.rows), :] for c in self.contacts])
        u = ca.SX.sym("u", N_U)
        D, H = m.sx("D"), m.sx("bias")
        Bu = ca.vertcat(ca.SX.zeros(N_Q - N_U), u)
        DinvJT = ca.solve(D, J.T)
        Dinv_rhs = ca.solve(D, Bu - H)
        lam = ca.solve(J @ DinvJT, -dJ - J @ Dinv_rhs)
        qdd = Dinv_rhs + DinvJT @ lam
        return {"J": J, "dJdq": dJ, "u": u, "qdd": qdd, "lam": lam}

    def sx_dynamics(self):
        """(q, qd, u) SX symbols and the SX expressions ``qdd`` and ``lam`` of equation (4).

        Returns
        -------
        q, qd, u : casadi.SX
            The symbols (14, 14, 8): ``model.q_sx``, ``model.qd_sx`` and the input.
        qdd : casadi.SX
            Accelerations (14,).
        lam : casadi.SX
            Constraint forces (``n_constraints``,).

        Examples
        --------
        >>> q, qd, u, qdd, lam = hybrid.domains[2].sx_dynamics()
        >>> u.shape, qdd.shape, lam.shape
        ((8, 1), (14, 1), (6, 1))
        """
        s = self._sx
        return self.model.q_sx, self.model.qd_sx, s["u"], s["qdd"], s["lam"]

    def sx_jacobian(self):
        """SX expressions of ``J_i(q)`` and ``dJ_i/dt qd``.

        Returns
        -------
        J : casadi.SX
            ``J_i`` (``n_constraints`` x 14) in ``model.q_sx``.
        dJdq : casadi.SX
            ``dJ_i/dt qd`` (``n_constraints``,) in ``model.q_sx`` and ``model.qd_sx``.

        Examples
        --------
        >>> J, dJdq = hybrid.domains[3].sx_jacobian()
        >>> J.shape, dJdq.shape
        ((5, 14), (5, 1))
        """
        return self._sx["J"], self._sx["dJdq"]

    def sx_input_affine(self):
        """SX expressions of ``f_i(x)`` (28) and ``g_i(x)`` (28x8), in ``model.q_sx``, ``qd_sx``.

        Returns
        -------
        f : casadi.SX
            The drift ``(qd, qdd(q, qd, 0))`` (28,).
        g : casadi.SX
            The input matrix ``(0; d qdd / du)`` (28, 8); exact, since ``qdd`` is affine in u.

        Examples
        --------
        >>> f, g = hybrid.domains[1].sx_input_affine()
        >>> f.shape, g.shape
        ((28, 1), (28, 8))
        """
        q, qd, u, qdd, _ = self.sx_dynamics()
        b = ca.jacobian(qdd, u)  # exact: qdd is affine in u
        a = ca.substitute(qdd, u, ca.SX.zeros(N_U))
        f = ca.vertcat(qd, a)
        g = ca.vertcat(ca.SX.zeros(N_Q, N_U), b)
        return f, g

    # -- numeric ---------------------------------------------------------------------------
    @cached_property
    def _dyn(self) -> CompiledFunction:
        # the walking cycle's domains compile their dynamics together, on all cores (each is
        # about 0.7 MB of C): the first domain asked sets the others' _dyn too
        todo = [d for d in getattr(self, "_siblings", ()) if d is not self
                and "_dyn" not in d.__dict__] if self.model._compile else []
        fns = []
        for d in [self, *todo]:
            q, qd, u, qdd, lam = d.sx_dynamics()
            fns.append(ca.Function(f"phase{d.index}_dyn_{d.model.hash}", [q, qd, u], [qdd, lam]))
        mine, *others = compile_all(fns, compile=self.model._compile)
        for d, compiled in zip(todo, others):
            d.__dict__["_dyn"] = compiled
        return mine

    @cached_property
    def _jac(self) -> CompiledFunction:
        J, dJ = self.sx_jacobian()
        m = self.model
        fn = ca.Function(f"phase{self.index}_jac_{m.hash}", [m.q_sx, m.qd_sx], [J, dJ])
        return CompiledFunction(fn, compile=m._compile)

    @cached_property
    def _affine(self) -> CompiledFunction:
        f, g = self.sx_input_affine()
        m = self.model
        fn = ca.Function(f"phase{self.index}_fg_{m.hash}", [ca.vertcat(m.q_sx, m.qd_sx)], [f, g])
        return CompiledFunction(fn, compile=m._compile)

    def dynamics(self, q, qd, u):
        """Accelerations ``qdd`` (14,) and constraint forces ``lam`` of equation (4).

        Parameters
        ----------
        q, qd : array_like (14,)
            Configuration and velocity.
        u : array_like (8,)
            Joint torques.

        Returns
        -------
        qdd : numpy.ndarray (14,)
        lam : numpy.ndarray (n_constraints,)
            The contact force (and, in phase 2, moment) that keeps the rows of ``J_i`` at rest.

        Examples
        --------
        Unactuated on the orbit's section state, the stance heel pushes up on the ground:

        >>> x = orbit.x_star
        >>> qdd, lam = hybrid.domains[1].dynamics(x[:14], x[14:], np.zeros(8))
        >>> qdd.shape, lam.shape, bool(lam[2] > 0)
        ((14,), (3,), True)
        """
        return self._dyn(q, qd, u)

    def jacobian(self, q, qd=None):
        """``J_i(q)`` and ``dJ_i/dt qd`` (zero velocity when ``qd`` is None).

        Parameters
        ----------
        q : array_like (14,)
        qd : array_like (14,), optional

        Returns
        -------
        J : numpy.ndarray (n_constraints, 14)
        dJdq : numpy.ndarray (n_constraints,)

        Examples
        --------
        The orbit's section state is a heel-roll state: ``J_1 qd = 0``.

        >>> x = orbit.x_star
        >>> J, dJdq = hybrid.domains[1].jacobian(x[:14], x[14:])
        >>> J.shape, bool(np.max(np.abs(J @ x[14:])) < 1e-12)
        ((3, 14), True)
        """
        return self._jac(q, np.zeros(N_Q) if qd is None else qd)

    def f_g(self, x):
        """Input-affine form: ``f_i(x)`` (28,) and ``g_i(x)`` (28, 8).

        Parameters
        ----------
        x : array_like (28,)

        Returns
        -------
        f : numpy.ndarray (28,)
        g : numpy.ndarray (28, 8)
            ``xdot = f + g u`` in this phase.

        Examples
        --------
        >>> x, u = orbit.x_star, np.full(8, 0.5)
        >>> f, g = hybrid.domains[1].f_g(x)
        >>> qdd, _ = hybrid.domains[1].dynamics(x[:14], x[14:], u)
        >>> bool(np.allclose((f + g @ u)[14:], qdd))
        True
        """
        return self._affine(x)

    def check_rank(self, q, tol: float = 1e-9) -> float:
        """Smallest singular value of ``J_i`` scaled by the largest; raise if rank-deficient.

        Parameters
        ----------
        q : array_like (14,)
        tol : float
            The smallest admissible ratio.

        Returns
        -------
        float
            ``sigma_min / sigma_max`` of ``J_i(q)``.

        Raises
        ------
        SingularConstraintError
            If the ratio is below ``tol``.

        Examples
        --------
        >>> ratio = hybrid.domains[1].check_rank(orbit.x_star[:14])
        >>> round(ratio, 3)
        0.591
        """
        J, _ = self.jacobian(q)
        s = np.linalg.svd(J, compute_uv=False)
        ratio = s[-1] / s[0]
        if ratio < tol:
            raise SingularConstraintError(
                f"phase {self.index} ({self.name}): constraint Jacobian J_{self.index} is "
                f"singular (sigma_min/sigma_max = {ratio:.2e}); contact set degenerate")
        return ratio

    def check_state(self, x, tol_velocity: float = 1e-8, tol_height: float = 1e-6) -> None:
        """Raise :class:`PhaseStateError` unless ``x`` lies on this phase's state manifold.

        Checks: finite, 28 entries, ``J_i`` of full rank, ``J_i qd = 0`` and every constrained
        point on the ground.

        Parameters
        ----------
        x : array_like (28,)
        tol_velocity : float
            Bound on ``|J_i qd|``, relative to ``max(1, |qd|)``.
        tol_height : float
            Bound on the height (m) of each constrained point.

        Raises
        ------
        PhaseStateError
            If ``x`` is not on the manifold.
        SingularConstraintError
            If ``J_i(q)`` is rank deficient (:meth:`check_rank`).

        Examples
        --------
        >>> from walkbmi.hybrid.domains import PhaseStateError
        >>> hybrid.domains[1].check_state(orbit.x_star)     # a heel-roll state: no error
        >>> x = orbit.x_star.copy()
        >>> x[2] += 0.01                                     # lift the robot 1 cm
        >>> try:
        ...     hybrid.domains[1].check_state(x)
        ... except PhaseStateError as err:
        ...     print(err)
        phase 1 (heel-roll): contact point st_h is at height 1.000e-02 m, not on the ground
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (2 * N_Q,):
            raise PhaseStateError(f"phase {self.index} ({self.name}): state must have shape "
                                  f"(28,), got {x.shape}")
        if not np.all(np.isfinite(x)):
            bad = np.flatnonzero(~np.isfinite(x)).tolist()
            raise PhaseStateError(f"phase {self.index} ({self.name}): state has non-finite "
                                  f"entries at {bad}")
        q, qd = x[:N_Q], x[N_Q:]
        self.check_rank(q)
        J, _ = self.jacobian(q)
        v = J @ qd
        if np.max(np.abs(v)) > tol_velocity * max(1.0, np.max(np.abs(qd))):
            raise PhaseStateError(f"phase {self.index} ({self.name}): constraint velocity "
                                  f"|J_{self.index} qd| = {np.max(np.abs(v)):.3e} is not zero")
        for c in self.contacts:
            if c.quantity.endswith("_rotation"):
                continue
            z = self.model.point(c.quantity, q)[2]
            if abs(z) > tol_height:
                raise PhaseStateError(f"phase {self.index} ({self.name}): contact point "
                                      f"{c.quantity} is at height {z:.3e} m, not on the ground")


def walking_domains(model) -> dict:
    """The three domains of the paper's cycle 1 -> 2 -> 3 -> 1, keyed by index.

    Parameters
    ----------
    model : BipedModel

    Returns
    -------
    dict
        ``{1: heel-roll, 2: flat-foot, 3: toe-roll}`` :class:`Domain` objects.

    Examples
    --------
    >>> from walkbmi.hybrid import walking_domains
    >>> {i: (d.name, d.n_constraints) for i, d in walking_domains(model).items()}
    {1: ('heel-roll', 3), 2: ('flat-foot', 6), 3: ('toe-roll', 5)}
    """
    domains = {
        1: Domain(1, "heel-roll", (ContactRows("st_h"),), model),
        2: Domain(2, "flat-foot", (ContactRows("st_h"), ContactRows("st_foot_rotation")), model),
        3: Domain(3, "toe-roll", (ContactRows("st_rt"), ContactRows("st_lt", (1, 2))), model),
    }
    for d in domains.values():
        d._siblings = tuple(domains.values())  # compiled together (Domain._dyn)
    return domains
