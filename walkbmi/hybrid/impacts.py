"""Discrete transitions: inelastic impacts (5)-(6), the identity reset, and the relabeling.

Impact: ``D (qd+ - qd-) = J^T Lam``, ``J qd+ = 0`` with ``J`` the Jacobian of the contact rows
that come to rest, solved as ``Lam = -(J D^-1 J^T)^-1 J qd-`` and ``qd+ = qd- + D^-1 J^T Lam``.
Configurations do not jump.

Relabeling (after the swing-heel strike ``3 -> 1``): mirror the robot in the sagittal plane and
swap stance and swing legs (x, yaw, roll and both hip rolls change sign), then move the origin
in (x, y) to the new stance heel, so one step is one period of a period-one gait.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walkbmi.coordinates import IDX, MIRROR_SIGNS, N_Q, N_U, SWAP_LEGS


def mirror_matrix() -> np.ndarray:
    """The orthogonal matrix ``S`` with ``q_mirrored = S q`` (sagittal mirror + leg swap)."""
    S = np.zeros((N_Q, N_Q))
    S[np.arange(N_Q), SWAP_LEGS] = MIRROR_SIGNS  # hip-roll signs are equal for both legs
    return S


def mirror_input_matrix() -> np.ndarray:
    """The input map matching :func:`mirror_matrix`: ``u_mirrored = S_u u``."""
    return mirror_matrix()[N_Q - N_U:, N_Q - N_U:]


@dataclass
class ImpactResult:
    """Result of one impact: post-impact velocity, impulse and diagnostics."""

    qd_plus: np.ndarray
    impulse: np.ndarray
    kinetic_energy_loss: float
    residual: float  # max |J qd+|


def impact(model, q, qd_minus, J) -> ImpactResult:
    """Inelastic impact (5)-(6) for contact rows with Jacobian ``J``."""
    D = model.mass_matrix(q)
    L = np.linalg.cholesky(D)
    DinvJT = np.linalg.solve(L.T, np.linalg.solve(L, J.T))
    A = J @ DinvJT
    s = np.linalg.svd(J, compute_uv=False)
    if s[-1] / s[0] < 1e-9:
        from walkbmi.hybrid.domains import SingularConstraintError

        raise SingularConstraintError(f"impact Jacobian is singular (sigma ratio {s[-1]/s[0]:.2e})")
    Lam = -np.linalg.solve(A, J @ qd_minus)
    qd_plus = qd_minus + DinvJT @ Lam
    ke = lambda v: 0.5 * v @ D @ v  # noqa: E731
    return ImpactResult(qd_plus, Lam, ke(qd_minus) - ke(qd_plus), float(np.max(np.abs(J @ qd_plus))))


def relabel(model, x) -> np.ndarray:
    """Mirror + swap legs, then put the new stance heel at the (x, y) origin."""
    S = mirror_matrix()
    q, qd = S @ x[:N_Q], S @ x[N_Q:]
    heel = model.point("st_h", q)
    q[IDX["x"]] -= heel[0]
    q[IDX["y"]] -= heel[1]
    return np.concatenate([q, qd])
