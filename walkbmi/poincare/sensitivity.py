"""Sensitivity of the Poincare Jacobian to the controller parameters, A-bar(xi) = dA/dxi.

Paper ref. [30], Theorem 2, in the form DESIGN.md explains: on the invariant orbit the states,
switching times, saltation projections and reset Jacobians do not depend on xi, so only the
closed-loop state matrix ``df_cl/dx = F_x + F_u Gamma_x(xi)`` does. Its derivative is analytic
in the xi-independent pieces (for outputs ``H`` with ``H E`` invertible,
``d Gamma_x = -(H E)^-1 dH (W + E Gamma_x)``), and the derivative of the discrete transition
matrix is propagated through the same Gauss-Legendre steps that give A (the derivative of the
discretization, exact for the computed A). Each parameter acts in one phase only; a phase's
derivatives are chained through the other phases' (fixed) maps.

Returns ``Abar`` with shape (21, 21, 275): ``A(xi + dxi) ~ A(xi) + sum_k Abar[:, :, k] dxi_k``,
the matrix of equation (18).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla

from walkbmi.control.params import ANKLE_INPUT, N_NT, N_XI, check_xi, phase_slices, unpack
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.coordinates import N_Q, N_U, NON_TRANSLATIONAL
from walkbmi.poincare import section
from walkbmi.poincare.variational import GAUSS_A, GAUSS_B, REM, PoincareJacobian

N_X = 2 * N_Q
K2_COLUMNS = tuple(NON_TRANSLATIONAL) + tuple(N_Q + j for j in NON_TRANSLATIONAL)


def gain_derivatives(i, pieces, mats):
    """The feedback's state gain ``Gamma_x`` (8x28) at an orbit node and its derivatives with
    respect to this phase's parameters (n_p x 8 x 28), in the xi order of
    :mod:`walkbmi.control.params` (vec of ``H[:, 3:]`` column-major, ``k = c * rows + r``)."""
    F_x, F_u, W, Eu, extra = pieces
    if i != 2:
        H = mats[f"H{i}"]
        Minv = np.linalg.inv(H @ Eu)
        Gx = -Minv @ H @ W
        R = W + Eu @ Gx  # d Gamma_x = -(H E)^-1 dH R
        dG = -np.einsum("ar,cb->crab", Minv, R[3:]).reshape(N_NT * N_U, N_U, N_X)
        return Gx, dG
    H, K2 = mats["H2"], mats["K2"]
    uA_prime, xd_prime = extra
    e_th = np.zeros(N_X)
    e_th[THETA_INDEX] = 1.0
    P = np.eye(N_X) - np.outer(xd_prime, e_th)
    duA = uA_prime * e_th - (K2 @ P)[0]  # the ankle law's gain (13)
    E_rem, E_A = Eu[:, REM], Eu[:, ANKLE_INPUT]
    Minv = np.linalg.inv(H @ E_rem)
    Grem = -Minv @ H @ (W + np.outer(E_A, duA))
    Gx = np.zeros((N_U, N_X))
    Gx[REM], Gx[ANKLE_INPUT] = Grem, duA
    R = W + np.outer(E_A, duA) + E_rem @ Grem
    dG_H = np.zeros((N_NT * (N_U - 1), N_U, N_X))
    dG_H[:, REM] = -np.einsum("ar,cb->crab", Minv, R[3:]).reshape(N_NT * (N_U - 1), N_U - 1,
                                                                   N_X)
    d_duA = -P[list(K2_COLUMNS)]  # row k: d(duA)/d(K2 entry k)
    dG_K = np.zeros((len(K2_COLUMNS), N_U, N_X))
    dG_K[:, ANKLE_INPUT] = d_duA
    dG_K[:, REM] = np.einsum("a,kb->kab", -Minv @ H @ E_A, d_duA)
    return Gx, np.concatenate([dG_H, dG_K])


def _stage_derivatives(i, pieces, mats):
    """df_cl/dx (28x28) and its derivatives w.r.t. this phase's parameters (n_p x 28 x 28)."""
    F_x, F_u = pieces[0], pieces[1]
    Gx, dG = gain_derivatives(i, pieces, mats)
    return F_x + F_u @ Gx, F_u @ dG


class Sensitivity:
    """A(xi) and A-bar(xi) on an orbit (reusing a :class:`PoincareJacobian`'s grid)."""

    def __init__(self, jacobian: PoincareJacobian):
        if jacobian.method != "gauss":
            raise ValueError("the sensitivity needs the Gauss-Legendre PoincareJacobian")
        self.pj = jacobian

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

    def compute(self, xi):
        """(A (21x21), A-bar (21x21x275)) at xi."""
        t0 = time.perf_counter()
        xi = check_xi(xi)
        mats = unpack(xi)
        pj = self.pj
        Pi, M, dM = {}, {}, {}
        for i in (1, 2, 3):
            x_end, g = pj.guard[i]
            f = pj.cl.rhs(i)(x_end, xi)[0]
            Pi[i] = np.eye(N_X) - np.outer(f, g) / (g @ f)
            Phi, dPhi = self._phase(i, mats)
            M[i] = Pi[i] @ Phi
            dM[i] = np.einsum("ab,kbc->kac", Pi[i], dPhi)
        D12, D31 = pj.D12, pj.D31
        E = list(section.COORDS)
        T = pj.T
        mono = M[1] @ D31 @ M[3] @ M[2] @ D12
        A = mono[E] @ T
        Abar = np.zeros((section.DIM, section.DIM, N_XI))
        left = {2: M[1] @ D31 @ M[3], 3: M[1] @ D31, 1: np.eye(N_X)}
        right = {2: D12, 3: M[2] @ D12, 1: D31 @ M[3] @ M[2] @ D12}
        for i, sl in phase_slices().items():
            dmono = np.einsum("ab,kbc,cd->kad", left[i], dM[i], right[i])
            Abar[:, :, sl] = np.einsum("kab,bc->akc", dmono[:, E, :], T).transpose(0, 2, 1)
        self.seconds = time.perf_counter() - t0
        return A, Abar
