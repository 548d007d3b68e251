"""Keep the decoupling matrices well conditioned during the BMI: a trust region in the metric in
which the closed loop actually depends on the outputs.

With outputs ``y = H e`` the feedback's state gain is ``Gamma_x = -(H E)^-1 H W`` (see
:mod:`walkbmi.poincare.variational`), so a step ``H -> H + dH`` changes it through
``(I + X)^-1`` with ``X = dH E (H E)^-1``. The first-order model (18) of A is accurate while
``X`` is small at every orbit point and breaks down, together with the controller, as
``H E`` approaches singularity: the raw ``|dxi|`` of (21) cannot see this (in the first BMI run
every step after the sixth, however short, raised the true spectral radius, while
``sigma_min/sigma_max`` of ``H E`` had fallen 10-20 fold). The constraint

    |dH_i E_i(s) (H_i E_i(s))^-1|_F <= kappa      at the orbit nodes s of phase i

is a second-order cone in dxi (affine argument), so the dxi-block stays an SDP. It also keeps
``H + dH`` invertible against ``E`` along the orbit (``|X|_2 <= kappa < 1``).
"""
from __future__ import annotations

import numpy as np

from walkbmi.control.params import OFFSETS, unpack
from walkbmi.coordinates import NON_TRANSLATIONAL
from walkbmi.poincare.variational import REM

OUTPUT_BLOCK = {1: "H1", 2: "H2", 3: "H3"}


def decoupling_matrices(pj, i, xi, every: int = 1):
    """``H_i E_i(s)`` at the Gauss nodes of phase i (stride ``every``), with the ``E_i`` rows."""
    H = unpack(xi)[OUTPUT_BLOCK[i]]
    nodes = [p for step in pj.nodes[i] for p in step][::every]
    Es = [p[3][:, REM] if i == 2 else p[3] for p in nodes]
    return H, Es


def conditioning(pj, xi) -> dict:
    """How well conditioned the decoupling matrices ``H_i E_i`` are along the orbit.

    Parameters
    ----------
    pj : walkbmi.poincare.variational.PoincareJacobian
        The orbit's variational Jacobian (its Gauss nodes ``pj.nodes``).
    xi : ndarray, shape (275,)
        Controller parameters.

    Returns
    -------
    dict
        Phase -> smallest ``sigma_min / sigma_max`` of ``H_i E_i`` over the orbit nodes.

    Examples
    --------
    >>> from walkbmi.bmi import conditioning
    >>> from walkbmi.control import xi0
    >>> {i: round(c, 4) for i, c in conditioning(pj, xi0()).items()}
    {1: 0.0021, 2: 0.0013, 3: 0.0014}
    """
    out = {}
    for i in (1, 2, 3):
        H, Es = decoupling_matrices(pj, i, xi)
        s = np.array([np.linalg.svd(H @ E, compute_uv=False) for E in Es])
        out[i] = float((s[:, -1] / s[:, 0]).min())
    return out


def relative_gains(pj, xi, every: int = 3) -> list:
    """The relative gains of the conditioning cones: ``X_s = dH[:, NT] @ C_s`` at the orbit nodes.

    Parameters
    ----------
    pj : walkbmi.poincare.variational.PoincareJacobian
        The orbit's variational Jacobian (its Gauss nodes ``pj.nodes``).
    xi : ndarray, shape (275,)
        Controller parameters.
    every : int
        Stride over the Gauss nodes.

    Returns
    -------
    list of tuple
        Per phase: (xi offset of H_i, rows of H_i, C (n_nodes, 11, rows)) with
        ``C_s = E(s)[NT] (H E(s))^-1`` (NT: the 11 non-translational coordinates).

    Examples
    --------
    >>> from walkbmi.bmi import relative_gains
    >>> from walkbmi.control import xi0
    >>> [(offset, rows, C.shape) for offset, rows, C in relative_gains(pj, xi0())]
    [(0, 8, (32, 11, 8)), (88, 7, (40, 11, 7)), (187, 8, (24, 11, 8))]
    """
    nt = list(NON_TRANSLATIONAL)
    out = []
    for i in (1, 2, 3):
        H, Es = decoupling_matrices(pj, i, xi, every)
        C = np.array([E[nt] @ np.linalg.inv(H @ E) for E in Es])
        out.append((OFFSETS[OUTPUT_BLOCK[i]][0], H.shape[0], C))
    return out



STATE_SCALE = np.concatenate([np.full(14, 0.01), np.full(14, 0.1)])  # 0.01 rad (m), 0.1 rad/s


def gain_deviation(pj, xi, xi_ref, every: int = 9):
    """The linearized deviation of the feedback gains from those of ``xi_ref`` along the orbit.

    The BMI alone only looks at rho(A): it can buy a small spectral radius with large
    feedback gains, which amplify off-orbit transients (contact forces, CoP). Penalizing this
    deviation keeps xi* close to xi0's gains where rho allows.

    Parameters
    ----------
    pj : walkbmi.poincare.variational.PoincareJacobian
        The orbit's variational Jacobian (its Gauss nodes ``pj.nodes``).
    xi : ndarray, shape (275,)
        Controller parameters at which the gains are linearized.
    xi_ref : ndarray, shape (275,)
        The reference parameters (xi0 in :func:`walkbmi.bmi.run_bmi`).
    every : int
        Stride over the Gauss nodes.

    Returns
    -------
    c : ndarray, shape (m,)
        The deviation at ``dxi = 0``.
    L : ndarray, shape (m, 275)
        Its derivative: ``c + L dxi ~ vec(Gamma_x(xi + dxi) - Gamma_x(xi_ref)) S / sqrt(n)``
        over every ``every``-th Gauss node (``S`` scales the state columns by
        :data:`STATE_SCALE`, so the entries are torques, N m, for a 0.01 rad, 0.1 rad/s state
        error; ``n`` nodes, so ``|c + L dxi|^2`` is the mean over the orbit).

    Examples
    --------
    >>> from walkbmi.bmi import gain_deviation
    >>> from walkbmi.control import xi0
    >>> c, L = gain_deviation(pj, xi0(), xi0())
    >>> c.shape, L.shape, float(np.abs(c).max())
    ((7392,), (7392, 275), 0.0)
    """
    from walkbmi.control.params import N_XI, phase_slices
    from walkbmi.poincare.sensitivity import gain_derivatives

    mats, mats_ref = unpack(xi), unpack(xi_ref)
    cs, Ls = [], []
    for i, sl in phase_slices().items():
        nodes = [p for step in pj.nodes[i] for p in step][::every]
        for p in nodes:
            G, dG = gain_derivatives(i, p, mats)
            G_ref, _ = gain_derivatives(i, p, mats_ref)
            L = np.zeros((G.size, N_XI))
            L[:, sl] = (dG * STATE_SCALE).reshape(dG.shape[0], -1).T
            cs.append(((G - G_ref) * STATE_SCALE).ravel())
            Ls.append(L)
    n = len(cs)
    return np.concatenate(cs) / np.sqrt(n), np.vstack(Ls) / np.sqrt(n)
