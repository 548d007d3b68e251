"""Sensitivity of the Poincare Jacobian to the controller parameters, A-bar(xi) = dA/dxi.

Paper ref. [30], Theorem 2. Why it is cheap: the desired evolution reproduces all 11
non-translational coordinates of the orbit exactly, so the outputs y_i = H_i (q - q_d,i(theta))
vanish on it for every xi (Assumption 3, orbit invariance, measured by ``walkbmi orbit``). On
this invariant orbit the states, switching times, saltation projections and reset Jacobians
therefore do not depend on xi; only the closed-loop state matrix
``df_cl/dx = F_x + F_u Gamma_x(xi)`` does, and dA/dxi_k is an integral along the fixed orbit of
Phi(T, s) d^2 f_cl/dx dxi_k Phi(s, 0), per phase and chained: one variational pass instead of
275 perturbed Jacobians. Its derivative is analytic
in the xi-independent pieces (for outputs ``H`` with ``H E`` invertible,
``d Gamma_x = -(H E)^-1 dH (W + E Gamma_x)``), and the derivative of the discrete transition
matrix is propagated through the same Gauss-Legendre steps that give A (the derivative of the
discretization, exact for the computed A). Each parameter acts in one phase only; a phase's
derivatives are chained through the other phases' (fixed) maps.

:meth:`Sensitivity.compute` evaluates that same derivative in reverse (outer-product) form.
One Gauss step is ``Phi_{n+1} = S_n Phi_n`` with ``S_n = I + h sum_j b_j A_j Z_j``,
``Z = G^-1 [I; I; I]`` and ``G_jl = delta_jl I - h a_jl A_l``. Every parameter perturbs a
stage matrix by a rank-1 term ``dA_l = u w^T`` (``u`` a column of ``-F_u (H E)^-1`` or, for K2,
the ankle direction ``v``; ``w`` a row of ``R[3:]`` or of ``d(duA)/dK2``), and then

    dS_n = (Q_l u) (w^T Z_l),   Q_l u = h b_l u + h^2 sum_j b_j A_j [G^-1 (a_{.l} (x) u)]_j,

so ``dPhi = sum_n L_n dS_n R_n`` (``L_n = S_{N-1}..S_{n+1}``, ``R_n = S_{n-1}..S_0``). Folding the
monodromy's other factors, the saltation projection, the section rows and ``T`` into ``L_n``
(21 rows, a backward pass) and ``R_n`` (21 columns, a forward pass), each phase's block of
A-bar is one GEMM over (step, stage) of 21-row left vectors and 21-column right vectors.
:meth:`Sensitivity.compute_forward` keeps the direct propagation of ``dPhi`` (n_p x 28 x 28)
through every step (slow; a check).

Returns ``Abar`` with shape (21, 21, 275): ``A(xi + dxi) ~ A(xi) + sum_k Abar[:, :, k] dxi_k``,
the matrix of equation (18).

**The ground-height input.** ``B = E Pi_1 Phi_1 b`` (:mod:`walkbmi.poincare.variational`) has
the same left vectors as A's heel-roll block and the one right vector ``b`` (the heel-roll
start's change per metre of ground), so :meth:`Sensitivity.compute_disturbance` gets
``Bbar = dB/dxi`` (21x1x275) from the same steps: nonzero in the ``H1`` columns only.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla

from walkbmi.control.params import N_NT, N_XI, check_xi, phase_slices, unpack
from walkbmi.coordinates import N_Q, N_U
from walkbmi.poincare import section
from walkbmi.poincare.variational import (GAUSS_A, GAUSS_B, K2_COLUMNS, PoincareJacobian,
                                          closed_loop_factors, stack_pieces)

N_X = 2 * N_Q


def _expand(i, Ug, Wr):
    """The full derivatives (n_p x rows x 28), in xi order, from rank-1 factors of one node
    (``Ug`` rows x n_u, ``Wr`` n_r x 28; see :func:`closed_loop_factors`)."""
    if i != 2:
        return np.einsum("ar,cb->crab", Ug, Wr).reshape(-1, Ug.shape[0], N_X)
    n_h = N_U - 1
    dH = np.einsum("ar,cb->crab", Ug[:, :n_h], Wr[:N_NT]).reshape(-1, Ug.shape[0], N_X)
    dK = np.einsum("a,kb->kab", Ug[:, n_h], Wr[N_NT:])
    return np.concatenate([dH, dK])


def gain_derivatives(i, pieces, mats):
    """The feedback's state gain ``Gamma_x`` (8x28) at an orbit node and its derivatives with
    respect to this phase's parameters (n_p x 8 x 28).

    Parameters
    ----------
    i : int
        Phase.
    pieces : tuple
        The node's :meth:`walkbmi.poincare.variational.Linearization.pieces`.
    mats : dict
        The unpacked xi matrices.

    Returns
    -------
    Gx : numpy.ndarray (8, 28)
    dG : numpy.ndarray (n_p, 8, 28)
        In the xi order of :mod:`walkbmi.control.params` (vec of ``H[:, 3:]`` column-major,
        ``k = c * rows + r``; then K2), from :func:`closed_loop_factors` (a batch of one).

    Examples
    --------
    Phase 1 has 88 parameters (``H1[:, 3:]``), phase 2 has 99 (``H2[:, 3:]`` and ``K2``):

    >>> from walkbmi.control.params import unpack, xi0
    >>> from walkbmi.poincare import gain_derivatives
    >>> lin = pj.lin                       # the Linearization of the orbit's closed loop
    >>> Gx, dG = gain_derivatives(1, lin.pieces(1, orbit.x_star), unpack(xi0()))
    >>> Gx.shape, dG.shape
    ((8, 28), (88, 8, 28))
    >>> x2 = orbit.closed_loop.hybrid.reset(1, orbit.x_star)[0]   # flat-foot start
    >>> gain_derivatives(2, lin.pieces(2, x2), unpack(xi0()))[1].shape
    (99, 8, 28)
    """
    f = closed_loop_factors(i, stack_pieces([pieces]), mats)
    return f.Gx[0], _expand(i, f.Ug[0], f.Wr[0])


def _stage_derivatives(i, pieces, mats):
    """df_cl/dx (28x28) and its derivatives w.r.t. this phase's parameters (n_p x 28 x 28)."""
    f = closed_loop_factors(i, stack_pieces([pieces]), mats)
    return f.A[0], _expand(i, f.U[0], f.Wr[0])


class Sensitivity:
    """A(xi) and A-bar(xi) on an orbit (reusing a :class:`PoincareJacobian`'s grid).

    Parameters
    ----------
    jacobian : PoincareJacobian
        Set up with ``method="gauss"`` (its Gauss-Legendre steps and node pieces are reused).

    Raises
    ------
    ValueError
        For a Jacobian of the adaptive method.

    Examples
    --------
    A-bar predicts the change of A for a small change of xi:

    >>> from walkbmi.control.params import xi0
    >>> from walkbmi.poincare import Sensitivity
    >>> A, Abar = Sensitivity(pj).compute(xi0())
    >>> dxi = np.zeros(275)
    >>> dxi[5] = 1e-6
    >>> A_moved = pj.jacobian(xi0() + dxi)
    >>> bool(np.allclose(A_moved - A, Abar @ dxi, rtol=0, atol=1e-10))
    True
    """

    def __init__(self, jacobian: PoincareJacobian):
        if jacobian.method != "gauss":
            raise ValueError("the sensitivity needs the Gauss-Legendre PoincareJacobian")
        self.pj = jacobian
        self.seconds = None  # of the last compute() / compute_forward() call

    def _phase_steps(self, i, mats):
        """All Gauss steps of phase i at once: the step matrices S (N x 28 x 28) and, per step
        and stage, ``Q_l U_l`` (N x 3 x 28 x n_u) and ``Wr_l Z_l`` (N x 3 x n_r x 28)."""
        h = np.asarray(self.pj.steps[i], dtype=float)
        n = h.size
        f = closed_loop_factors(i, self.pj.stacked[i], mats)
        A, U, Wr = f.A, f.U, f.Wr
        A = A.reshape(n, 3, N_X, N_X)
        n_u = U.shape[2]
        U = U.reshape(n, 3, N_X, n_u)
        Wr = Wr.reshape(n, 3, Wr.shape[1], N_X)
        # G (N x 84 x 84), block (j, l) = delta_jl I - h a_jl A_l
        G = (-h[:, None, None, None, None] * GAUSS_A[None, :, :, None, None]
             * A[:, None]).transpose(0, 1, 3, 2, 4).reshape(n, 3 * N_X, 3 * N_X)
        G += np.eye(3 * N_X)
        # right-hand sides: [I; I; I] for Z, and block j = a_jl U_l for each stage l
        X = (GAUSS_A[None, :, None, :, None]
             * U.transpose(0, 2, 1, 3)[:, None]).reshape(n, 3 * N_X, 3 * n_u)
        rhs = np.concatenate([np.broadcast_to(np.tile(np.eye(N_X), (3, 1)),
                                              (n, 3 * N_X, N_X)), X], axis=2)
        sol = np.linalg.solve(G, rhs)
        Z = sol[:, :, :N_X]
        hbA = ((h[:, None] * GAUSS_B)[:, :, None, None] * A).transpose(0, 2, 1, 3).reshape(
            n, N_X, 3 * N_X)  # [h b_1 A_1, h b_2 A_2, h b_3 A_3]
        S = hbA @ Z
        S += np.eye(N_X)
        QU = (h[:, None, None] * hbA) @ sol[:, :, N_X:]  # h^2 sum_j b_j A_j [G^-1 X_l]_j
        QU = QU.reshape(n, N_X, 3, n_u).transpose(0, 2, 1, 3)
        QU += (h[:, None] * GAUSS_B)[:, :, None, None] * U
        WZ = Wr @ Z.reshape(n, 3, N_X, N_X)
        return S, QU, WZ

    def _chain(self, M):
        """A from the phase maps ``M[i]`` (saltation included) and, per phase, the factors left
        and right of it in the monodromy ``M1 D31 M3 M2 D12``."""
        D12, D31 = self.pj.D12, self.pj.D31
        mono = self.pj._monodromy(M)
        left = {2: M[1] @ D31 @ M[3], 3: M[1] @ D31, 1: np.eye(N_X)}
        right = {2: D12, 3: M[2] @ D12, 1: D31 @ M[3] @ M[2] @ D12}
        return mono[list(section.COORDS)] @ self.pj.T, left, right

    def compute(self, xi):
        """(A (21x21), A-bar (21x21x275)) at xi (reverse accumulation; see the module doc).

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        A : numpy.ndarray (21, 21)
            The Poincare Jacobian (the same as ``jacobian.jacobian(xi)``).
        Abar : numpy.ndarray (21, 21, 275)
            ``dA / dxi``; the time it took is in ``self.seconds``.

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        >>> from walkbmi.control.params import xi0
        >>> from walkbmi.poincare import Sensitivity
        >>> A, Abar = Sensitivity(pj).compute(xi0())
        >>> Abar.shape, bool(np.allclose(A, pj.jacobian(xi0()), rtol=0, atol=1e-10))
        ((21, 21, 275), True)
        """
        t0 = time.perf_counter()
        A, Abar, _ = self._reverse(check_xi(xi))
        self.seconds = time.perf_counter() - t0
        return A, Abar

    @staticmethod
    def _sweeps(S, lam_end, rho_start):
        """The adjoint products along one phase's Gauss steps ``S``: ``lam[k]`` = lam_end
        S_{N-1}..S_{k+1} and ``rho[k]`` = S_{k-1}..S_0 rho_start."""
        n = S.shape[0]
        lam = np.empty((n,) + lam_end.shape)
        rho = np.empty((n,) + rho_start.shape)
        lam[-1], rho[0] = lam_end, rho_start
        for k in range(n - 1, 0, -1):
            lam[k - 1] = lam[k] @ S[k]
        for k in range(n - 1):
            rho[k + 1] = S[k] @ rho[k]
        return lam, rho

    def _reverse(self, xi):
        """A, A-bar and what :meth:`compute_disturbance` reuses of phase 1 (its Gauss steps,
        saltation and left sweep)."""
        mats = unpack(xi)
        pj = self.pj
        Pi, M, steps = {}, {}, {}
        for i in (1, 2, 3):
            Pi[i] = pj.saltation(i, xi)
            steps[i] = self._phase_steps(i, mats)
            Phi = np.eye(N_X)
            for S in steps[i][0]:
                Phi = S @ Phi
            M[i] = Pi[i] @ Phi
        A, left, right = self._chain(M)
        E, T = list(section.COORDS), pj.T
        Abar = np.zeros((section.DIM, section.DIM, N_XI))
        nd = section.DIM
        for i, sl in phase_slices().items():
            S, QU, WZ = steps[i]
            n = S.shape[0]
            # rows E of left Pi S_{N-1}..S_{n+1}, and S_{n-1}..S_0 right T
            lam, rho = self._sweeps(S, (left[i] @ Pi[i])[E], right[i] @ T)
            if i == 1:
                lam1 = lam
            Lv = (lam[:, None] @ QU).reshape(3 * n, nd, -1)  # (step, stage) x 21 x n_u
            Rv = (WZ @ rho[:, None]).reshape(3 * n, -1, nd)  # (step, stage) x n_r x 21
            # contract over (step, stage) as one small GEMM per output row a (a batched matmul:
            # each product stays below OpenBLAS's threading threshold, which matters on a
            # loaded 2-core machine where one threaded GEMM of this size can stall for ~16 ms)
            Lt = np.ascontiguousarray(Lv.transpose(1, 2, 0))  # 21 x n_u x (step, stage)
            if i != 2:
                n_u, n_r = Lv.shape[2], Rv.shape[1]
                X = (Lt @ Rv.reshape(3 * n, -1)).reshape(nd, n_u, n_r, nd)
                Abar[:, :, sl] = X.transpose(0, 3, 2, 1).reshape(nd, nd, n_u * n_r)
            else:
                n_h = N_U - 1
                RH = np.ascontiguousarray(Rv[:, :N_NT]).reshape(3 * n, -1)
                X = (Lt[:, :n_h] @ RH).reshape(nd, n_h, N_NT, nd)
                a = sl.start
                Abar[:, :, a:a + n_h * N_NT] = X.transpose(0, 3, 2, 1).reshape(nd, nd, -1)
                RK = np.ascontiguousarray(Rv[:, N_NT:]).reshape(3 * n, -1)
                XK = (Lt[:, n_h:n_h + 1] @ RK).reshape(nd, len(K2_COLUMNS), nd)
                Abar[:, :, a + n_h * N_NT:sl.stop] = XK.transpose(0, 2, 1)
        return A, Abar, (steps[1], Pi[1], lam1)

    def compute_disturbance(self, xi):
        """(A, A-bar, B, B-bar) at xi: the Jacobians of the disturbed map and their xi-derivatives.

        ``B = dP/dw`` is the ground-height input's Jacobian
        (:meth:`walkbmi.poincare.PoincareJacobian.disturbance_jacobian`); ``Bbar = dB/dxi`` by
        the same reverse accumulation as A-bar (module doc). Only the heel-roll flow carries
        ``b`` to the section, so ``Bbar`` vanishes outside the ``H1`` columns.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        A : numpy.ndarray (21, 21)
        Abar : numpy.ndarray (21, 21, 275)
            The same as :meth:`compute`.
        B : numpy.ndarray (21, 1)
        Bbar : numpy.ndarray (21, 1, 275)
            ``B(xi + dxi) ~ B(xi) + Bbar @ dxi``; the time of the whole call is in
            ``self.seconds``.

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        B-bar predicts the change of B for a small change of the heel-roll outputs:

        >>> from walkbmi.control.params import xi0
        >>> from walkbmi.poincare import Sensitivity
        >>> A, Abar, B, Bbar = Sensitivity(pj).compute_disturbance(xi0())
        >>> B.shape, Bbar.shape, bool(np.all(Bbar[:, :, 88:] == 0))
        ((21, 1), (21, 1, 275), True)
        >>> dxi = np.zeros(275)
        >>> dxi[5] = 1e-6
        >>> B_moved = pj.disturbance_jacobian(xi0() + dxi)
        >>> bool(np.allclose(B_moved - B, Bbar @ dxi, rtol=0, atol=1e-10))
        True
        """
        t0 = time.perf_counter()
        xi = check_xi(xi)
        A, Abar, ((S, QU, WZ), Pi, lam) = self._reverse(xi)  # lam: rows E of Pi_1 S..S
        E, nd = list(section.COORDS), section.DIM
        n = S.shape[0]
        _, rho = self._sweeps(S, lam[-1], self.pj.heel_strike_jump(xi)[:, None])  # S..S_0 b
        Phi_b = S[-1] @ rho[-1]
        B = (Pi @ Phi_b)[E]
        Lv = (lam[:, None] @ QU).reshape(3 * n, nd, -1)  # (step, stage) x 21 x n_u
        Rv = (WZ @ rho[:, None]).reshape(3 * n, -1)  # (step, stage) x n_r
        n_u, n_r = Lv.shape[2], Rv.shape[1]
        Lt = np.ascontiguousarray(Lv.transpose(1, 2, 0))  # 21 x n_u x (step, stage)
        X = Lt @ Rv  # 21 x n_u x n_r
        Bbar = np.zeros((nd, 1, N_XI))
        Bbar[:, 0, phase_slices()[1]] = X.transpose(0, 2, 1).reshape(nd, n_u * n_r)
        self.seconds = time.perf_counter() - t0
        return A, Abar, B, Bbar

    def _phase(self, i, mats):
        pj = self.pj
        n_p = None
        Phi = np.eye(N_X)
        dPhi = None
        for h, nodes in zip(pj.steps[i], pj.nodes[i]):
            stages = [_stage_derivatives(i, p, mats) for p in nodes]
            As = [s[0] for s in stages]
            dAs = [s[1] for s in stages]
            if dPhi is None:
                n_p = dAs[0].shape[0]
                dPhi = np.zeros((n_p, N_X, N_X))
            G = np.eye(3 * N_X)
            for j in range(3):
                for l in range(3):
                    G[j * N_X:(j + 1) * N_X, l * N_X:(l + 1) * N_X] -= h * GAUSS_A[j, l] * As[l]
            lu = sla.lu_factor(G)
            Y = sla.lu_solve(lu, np.vstack([Phi] * 3)).reshape(3, N_X, N_X)
            dAY = [dAs[l] @ Y[l] for l in range(3)]  # n_p x 28 x 28 each
            rhs = np.stack([dPhi + h * sum(GAUSS_A[j, l] * dAY[l] for l in range(3))
                            for j in range(3)])  # 3 x n_p x 28 x 28
            rhs = rhs.transpose(0, 2, 1, 3).reshape(3 * N_X, n_p * N_X)
            dY = sla.lu_solve(lu, rhs).reshape(3, N_X, n_p, N_X).transpose(0, 2, 1, 3)
            Phi = Phi + h * sum(GAUSS_B[j] * As[j] @ Y[j] for j in range(3))
            dPhi = dPhi + h * sum(GAUSS_B[j] * (dAY[j] + np.einsum("ab,kbc->kac", As[j], dY[j]))
                                  for j in range(3))
        return Phi, dPhi

    def compute_forward(self, xi):
        """(A, A-bar) at xi by propagating the full dPhi (n_p x 28 x 28) through every Gauss
        step: the reference for :meth:`compute` (same result; about 100 times slower).

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        A : numpy.ndarray (21, 21)
        Abar : numpy.ndarray (21, 21, 275)

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        On a coarse grid (one Gauss step per interval, to keep the example short):

        >>> from walkbmi.control.params import xi0
        >>> from walkbmi.poincare import PoincareJacobian, Sensitivity
        >>> sens = Sensitivity(PoincareJacobian.from_orbit(orbit, substeps=1))
        >>> _, forward = sens.compute_forward(xi0())
        >>> _, reverse = sens.compute(xi0())
        >>> bool(np.allclose(forward, reverse, rtol=0, atol=1e-10 * np.abs(reverse).max()))
        True
        """
        t0 = time.perf_counter()
        xi = check_xi(xi)
        mats = unpack(xi)
        pj = self.pj
        Pi, M, dM = {}, {}, {}
        for i in (1, 2, 3):
            Pi[i] = pj.saltation(i, xi)
            Phi, dPhi = self._phase(i, mats)
            M[i] = Pi[i] @ Phi
            dM[i] = np.einsum("ab,kbc->kac", Pi[i], dPhi)
        A, left, right = self._chain(M)
        E, T = list(section.COORDS), pj.T
        Abar = np.zeros((section.DIM, section.DIM, N_XI))
        for i, sl in phase_slices().items():
            dmono = np.einsum("ab,kbc,cd->kad", left[i], dM[i], right[i])
            Abar[:, :, sl] = np.einsum("kab,bc->akc", dmono[:, E, :], T).transpose(0, 2, 1)
        self.seconds = time.perf_counter() - t0
        return A, Abar
