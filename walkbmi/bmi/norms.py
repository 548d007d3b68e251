"""System norms of the linearized disturbed map ``z_{k+1} = A z_k + B w_k``, ``y_k = C z_k``.

The ground-height sequence ``w_k`` (one height per step, m) drives the section error ``z_k``;
``y_k`` is the performance output the robust BMI objectives weigh
(:func:`walkbmi.bmi.robust.performance_matrix`). These are the *true* norms, evaluated on a given
linearization, against which the LMI certificates of :mod:`walkbmi.bmi.robust` are checked:

* :func:`hinf_norm`: the H-infinity norm ``sup_theta sigma_max(C (e^{i theta} I - A)^-1 B)``,
  the worst gain from any square-summable ground sequence to ``y`` (by a frequency sweep that
  includes the angles of A's eigenvalues, refined by a bounded scalar search around its peak);
* :func:`h2_norm`: the H2 norm ``sqrt(trace(C X C^T))``, ``X = A X A^T + B B^T``, the rms of
  ``y`` under white ground heights of unit variance per step (discrete Lyapunov equation).

Both are infinite when ``rho(A) >= 1``.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize_scalar


def _check(A, B, C):
    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n:
        raise ValueError(f"shapes do not fit z' = A z + B w, y = C z: A {A.shape}, "
                         f"B {B.shape}, C {C.shape}")
    return A, B, C


def frequency_gain(A, B, C, theta) -> np.ndarray:
    """The gain ``sigma_max(C (e^{i theta} I - A)^-1 B)`` at each frequency ``theta``.

    Parameters
    ----------
    A, B, C : ndarray
        The discrete system ``z+ = A z + B w``, ``y = C z``.
    theta : float or array_like
        Frequencies (rad per step, 0 to pi): 0 is a constant input, pi one that alternates
        from step to step.

    Returns
    -------
    ndarray
        One gain per frequency; their supremum is :func:`hinf_norm`.

    Examples
    --------
    >>> from walkbmi.bmi.norms import frequency_gain
    >>> frequency_gain(np.array([[0.5]]), np.ones((1, 1)), np.ones((1, 1)), [0.0, np.pi]).round(4)
    array([2.    , 0.6667])
    """
    theta = np.atleast_1d(np.asarray(theta, dtype=float))
    n = A.shape[0]
    Z = np.exp(1j * theta)[:, None, None] * np.eye(n) - A
    G = C @ np.linalg.solve(Z, np.broadcast_to(B, (len(theta),) + B.shape))
    return np.linalg.norm(G, ord=2, axis=(1, 2))


def hinf_norm(A, B, C, grid: int = 2048) -> float:
    """The H-infinity norm of ``z' = A z + B w, y = C z`` (discrete time, D = 0).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    grid : int
        Angles of the uniform sweep over [0, pi] (the angles of A's eigenvalues are added).

    Returns
    -------
    float
        ``sup_theta sigma_max(C (e^{i theta} I - A)^-1 B)``; ``inf`` when ``rho(A) >= 1``.

    Raises
    ------
    ValueError
        If the shapes do not fit.

    Examples
    --------
    A first-order lag ``z' = a z + w`` peaks at theta = 0 with gain ``1 / (1 - a)``:

    >>> from walkbmi.bmi.norms import hinf_norm
    >>> round(hinf_norm([[0.9]], [[1.0]], [[1.0]]), 6)
    10.0
    >>> hinf_norm([[1.1]], [[1.0]], [[1.0]])
    inf
    """
    A, B, C = _check(A, B, C)
    ev = np.linalg.eigvals(A)
    if np.abs(ev).max() >= 1:
        return float("inf")
    theta = np.unique(np.concatenate([np.linspace(0.0, np.pi, grid), np.abs(np.angle(ev))]))
    g = frequency_gain(A, B, C, theta)
    k = int(np.argmax(g))
    lo, hi = theta[max(k - 1, 0)], theta[min(k + 1, len(theta) - 1)]
    best = float(g[k])
    if hi > lo:
        res = minimize_scalar(lambda t: -frequency_gain(A, B, C, t)[0], bounds=(lo, hi),
                              method="bounded", options={"xatol": 1e-12})
        best = max(best, float(-res.fun))
    return best


def h2_norm(A, B, C) -> float:
    """The H2 norm of ``z' = A z + B w, y = C z`` (discrete time, D = 0).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)

    Returns
    -------
    float
        ``sqrt(trace(C X C^T))`` with the controllability Gramian ``X = A X A^T + B B^T``;
        ``inf`` when ``rho(A) >= 1``.

    Raises
    ------
    ValueError
        If the shapes do not fit.

    Examples
    --------
    ``z' = a z + w``: the impulse response ``1, a, a^2, ...`` has energy ``1 / (1 - a^2)``:

    >>> from walkbmi.bmi.norms import h2_norm
    >>> round(h2_norm([[0.6]], [[1.0]], [[1.0]]) ** 2, 6)
    1.5625
    """
    A, B, C = _check(A, B, C)
    if np.abs(np.linalg.eigvals(A)).max() >= 1:
        return float("inf")
    X = sla.solve_discrete_lyapunov(A, B @ B.T)
    return float(np.sqrt(max(np.trace(C @ X @ C.T), 0.0)))
