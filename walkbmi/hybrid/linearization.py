"""The open-loop linearization of the constrained dynamics (2)-(3) of one phase.

``qdd(q, qd, u)`` solves the KKT system ``D qdd - J^T lam = B u - (C qd + G)``,
``J qdd + dJ = 0``; its derivatives follow by implicit differentiation of that system, with the
torques' derivatives from the recursive Newton-Euler expression (:mod:`walkbmi.model.rnea`):
one (14 + k)-square solve gives ``d(qdd, lam) / d(x, u)``. The closed loop's Jacobian
(:class:`walkbmi.poincare.Linearization`) and the gait polish's state-transition matrices
(:mod:`walkbmi.gait.polish`) both build on it.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from walkbmi.compiled import compile_all
from walkbmi.coordinates import N_Q, N_U
from walkbmi.model.rnea import inverse_dynamics

N_X = 2 * N_Q


def saltation(f, grad) -> np.ndarray:
    """The saltation projection ``I - f grad^T / (grad . f)`` of a flow with vector field ``f``
    crossing a guard of gradient ``grad``: how a start perturbation reaches the guard once the
    crossing time moves with it (rank 27, range tangent to the guard)."""
    return np.eye(len(f)) - np.outer(f, grad) / (grad @ f)


class OpenLoopLinearization:
    """``d(qdd, lam) / d(x, u)`` of each phase's constrained dynamics, for any input.

    Parameters
    ----------
    hybrid : walkbmi.hybrid.HybridModel
        Its model and domains give the expressions (compiled once per model and phase).

    Examples
    --------
    The state matrix of ``x' = (qd, qdd(x, u))`` matches central differences of the dynamics:

    >>> from walkbmi.hybrid.linearization import OpenLoopLinearization
    >>> lin = OpenLoopLinearization(hybrid)
    >>> x, u = orbit.x_star, np.zeros(8)
    >>> A = lin.state_matrix(1, x, u)
    >>> def f(x):
    ...     return np.concatenate([x[14:], hybrid.domains[1].dynamics(x[:14], x[14:], u)[0]])
    >>> A_fd = np.column_stack([(f(x + 1e-6 * e) - f(x - 1e-6 * e)) / 2e-6 for e in np.eye(28)])
    >>> bool(np.abs(A - A_fd).max() < 1e-4 * np.abs(A).max())
    True
    """

    def __init__(self, hybrid):
        self.hybrid = hybrid
        self.model = hybrid.model
        self.B = self.model.B

    def _kkt_pieces(self, i):
        cache = self.__dict__.setdefault("_kkt", {})
        if i not in cache:  # the three phases at once, compiled in parallel (0.7-0.9 MB of C each)
            m = self.model
            q, qd = m.q_sx, m.qd_sx
            qdd = ca.SX.sym("qdd", N_Q)
            todo, fns = [j for j in (1, 2, 3) if j not in cache], []
            for j in todo:
                lam = ca.SX.sym("lam", self.hybrid.domains[j].n_constraints)
                J, dJ = self.hybrid.domains[j].sx_jacobian()
                tau = inverse_dynamics(m.params, q, qd, qdd)
                c = J @ qdd + dJ
                outs = [ca.jacobian(tau, q), ca.jacobian(tau, qd), ca.jacobian(J.T @ lam, q),
                        ca.jacobian(c, q), ca.jacobian(c, qd), J, m.sx("D")]
                fns.append(ca.Function(f"lin{j}_{m.hash}", [q, qd, qdd, lam], outs))
            cache.update(zip(todo, compile_all(fns, compile=m._compile)))
        return cache[i]

    def open_loop(self, i, x, u):
        """``F_x`` (14x28, the qdd rows) and ``F_u`` (14x8) at (x, u).

        Implicit differentiation of the constrained dynamics: one KKT solve with the mass
        matrix, the contact Jacobian and the derivatives of the recursive Newton-Euler torques.

        Parameters
        ----------
        i : int
            Phase.
        x : array_like (28,)
        u : array_like (8,)

        Returns
        -------
        F_x : numpy.ndarray (14, 28)
            ``d qdd / dx``.
        F_u : numpy.ndarray (14, 8)
            ``d qdd / du``.
        qdd : numpy.ndarray (14,)
            The accelerations at (x, u).

        Examples
        --------
        ``qdd`` is affine in u, so ``F_u`` is the input block of the input-affine form:

        >>> from walkbmi.hybrid.linearization import OpenLoopLinearization
        >>> F_x, F_u, qdd = OpenLoopLinearization(hybrid).open_loop(1, orbit.x_star, np.zeros(8))
        >>> _, g = hybrid.domains[1].f_g(orbit.x_star)
        >>> F_x.shape, bool(np.allclose(F_u, g[14:]))
        ((14, 28), True)
        """
        sol, qdd, _ = self._kkt_solve(i, x, u)
        return sol[:N_Q, :N_X], sol[:N_Q, N_X:], qdd

    def state_matrix(self, i, x, u) -> np.ndarray:
        """``d/dx (qd, qdd(x, u))`` (28x28) at fixed input: the matrix of the variational
        equation ``Phi' = A(t) Phi`` of an open-loop flow.

        Parameters
        ----------
        i : int
            Phase.
        x : array_like (28,)
        u : array_like (8,)

        Returns
        -------
        numpy.ndarray (28, 28)

        Examples
        --------
        The upper blocks are ``d qd / dx``; the lower ones :meth:`open_loop`'s ``F_x``:

        >>> from walkbmi.hybrid.linearization import OpenLoopLinearization
        >>> lin = OpenLoopLinearization(hybrid)
        >>> A = lin.state_matrix(2, orbit.x_star, np.zeros(8))
        >>> bool(np.all(A[:14, 14:] == np.eye(14))), bool(np.all(A[:14, :14] == 0))
        (True, True)
        """
        A = np.zeros((N_X, N_X))
        A[:N_Q, N_Q:] = np.eye(N_Q)
        A[N_Q:] = self.open_loop(i, x, u)[0]
        return A

    def open_loop_forces(self, i, x, u):
        """``d lam / dx`` (k x 28) and ``d lam / du`` (k x 8) of the constraint forces of (4).

        The lower rows of the same KKT solve as :meth:`open_loop` (``k`` the phase's number of
        constraints: 3, 6, 5).

        Parameters
        ----------
        i : int
            Phase.
        x : array_like (28,)
        u : array_like (8,)

        Returns
        -------
        Lam_x : numpy.ndarray (k, 28)
            ``d lam / dx`` at fixed ``u``.
        Lam_u : numpy.ndarray (k, 8)
            ``d lam / du``.
        lam : numpy.ndarray (k,)
            The constraint forces at (x, u).

        Examples
        --------
        ``lam`` is affine in u, so ``Lam_u`` is exact for any change of the input:

        >>> from walkbmi.hybrid.linearization import OpenLoopLinearization
        >>> x, u = orbit.x_star, np.zeros(8)
        >>> Lam_x, Lam_u, lam = OpenLoopLinearization(hybrid).open_loop_forces(1, x, u)
        >>> du = np.linspace(-1.0, 1.0, 8)
        >>> _, lam_moved = hybrid.domains[1].dynamics(x[:14], x[14:], u + du)
        >>> Lam_x.shape, bool(np.allclose(lam_moved - lam, Lam_u @ du, rtol=0, atol=1e-9))
        ((3, 28), True)
        """
        sol, _, lam = self._kkt_solve(i, x, u)
        return sol[N_Q:, :N_X], sol[N_Q:, N_X:], lam

    def _kkt_solve(self, i, x, u):
        """``d(qdd, lam) / d(x, u)`` ((14 + k) x 36) by one KKT solve, and ``qdd``, ``lam``."""
        x = np.asarray(x, dtype=float)
        q, qd = x[:N_Q], x[N_Q:]
        qdd, lam = self.hybrid.domains[i].dynamics(q, qd, u)
        tq, tqd, jl, cq, cqd, J, D = self._kkt_pieces(i)(q, qd, qdd, lam)
        k = J.shape[0]
        K = np.block([[D, -J.T], [J, np.zeros((k, k))]])
        rhs = np.zeros((N_Q + k, N_X + N_U))
        rhs[:N_Q, :N_Q] = -(tq - jl)
        rhs[:N_Q, N_Q:N_X] = -tqd
        rhs[N_Q:, :N_Q] = -cq
        rhs[N_Q:, N_Q:N_X] = -cqd
        rhs[:N_Q, N_X:] = self.B
        return np.linalg.solve(K, rhs), qdd, lam
