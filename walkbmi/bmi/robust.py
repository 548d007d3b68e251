"""A robust BMI step: lower the H-infinity or H2 norm from the ground heights to the section error.

The linearized disturbed Poincare map (:meth:`walkbmi.poincare.PoincareJacobian.jacobians`,
:meth:`walkbmi.poincare.Sensitivity.compute_disturbance`) is

    z_{k+1} = A z_k + B w_k,    y_k = C z_k,    C = diag(c)  (:func:`performance_matrix`)

with ``w_k`` the height (m) of step k's heel strike above its stance tile and ``z_k`` the
section error (10 angles, rad, and 11 rates, rad/s, :mod:`walkbmi.poincare.section`). The
performance output is the section error itself, weighed by ``c`` (a scalar: the whole error, an
angle error of 1 rad counting as a rate error of 1 rad/s; a 21-vector: per coordinate). A
scalar ``c`` scales the norm and not the steps (the step's cost is the norm relative to the
iterate's own). The first-order model of a step ``dxi`` is ``Ahat = A + Abar dxi``,
``Bhat = B + Bbar dxi``.

**H-infinity** (discrete bounded-real lemma): ``|G|_inf < gamma`` iff some ``P > 0`` has

    [[P - C^T C,  0,        Ahat^T P],
     [0,          gamma^2,  Bhat^T P],
     [P Ahat,     P Bhat,   P       ]]  >  0

(the Schur complement of the last block is ``-[[Ahat^T P Ahat - P + C^T C, Ahat^T P Bhat],
[., Bhat^T P Bhat - gamma^2]]``, the lemma's usual form). It is bilinear in (P, dxi), and
linear in (P, gamma^2) for fixed dxi and in (dxi, gamma^2) for fixed P.

**H2**: ``|G|_2^2 < nu`` iff some ``P > 0`` has ``[[P - C^T C, Ahat^T P], [P Ahat, P]] > 0``
(``P`` above the observability Gramian) and ``trace(Bhat^T P Bhat) < nu``: again linear in dxi
for fixed P (the trace a second-order cone in ``L Bhat``, ``P = L^T L``).

The step alternates, as :func:`walkbmi.bmi.step.bmi_step` does:

* P-block (dxi fixed): for H-infinity the SDP ``min gamma^2`` over (P, gamma^2) (the certified
  bound of the current model, within the solver's tolerance of its true norm); for H2 the
  closed form of :func:`h2_certificate` (the Gramian of ``Ahat / s``, ``s`` just below 1:
  the room the next block has to move Ahat, :attr:`BMISettings.norm_slack`);
* dxi-block (P fixed): the SDP ``min gamma^2 / gamma_0^2 + eta / w [+ mu |c + L dxi|^2]`` with
  the lemma's LMI, the trust region ``|dxi|^2 <= eta <= eta_max``, the conditioning cones of
  :mod:`walkbmi.bmi.conditioning` and **the paper's Lyapunov condition** (20) with the
  W-block's W: ``[[W, Ahat W], [., r^2 W]] >= 0`` (:func:`walkbmi.bmi.step.lyapunov_lmi`) for
  ``r = max(rho_bound, rho(A) + delta)``,
  i.e. the first-order model's spectral radius stays within the bound, or, above it, does not
  grow (beyond ``delta``). ``gamma_0`` is the start's certified bound (the cost is relative).

Each dxi-block starts feasible at the previous dxi; for H-infinity the P-block's optimum is at
most the previous certified bound, so that bound never rises (for H2 the P-block's room may
raise it by up to the slack; the best alternation is kept). The alternation stops when ``w``
times the cost improves by less than ``tol``: a partial optimum, the guarantee of alternating
methods (as for the rho step). Every reported bound is :func:`certified_bound` of the P at hand,
exact whatever the solvers' tolerances. Inside, the problem is balanced
(:func:`walkbmi.bmi.step.balance`) and scaled so that the start's true norm is 1 (the norms are
linear in B and in C). A failed SDP raises :class:`walkbmi.bmi.BMIError`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from walkbmi.bmi.norms import h2_norm, hinf_norm
from walkbmi.bmi.settings import BMI_DEFAULTS as D
from walkbmi.bmi.step import (BMIError, _decoupling_cones, balance_scale,
                              compress_least_squares, lyapunov_W, lyapunov_lmi, solve_sdp)

#: the objectives of :func:`walkbmi.bmi.run_bmi` and ``walkbmi bmi --objective``
OBJECTIVES = ("rho", "hinf", "h2")
#: the robust ones, with the norm each minimizes
NORMS = {"hinf": hinf_norm, "h2": h2_norm}


def check_objective(objective) -> str:
    """The objective's name, checked.

    Parameters
    ----------
    objective : str
        ``"rho"`` (the paper's spectral radius), ``"hinf"`` or ``"h2"``.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        For a name not in :data:`OBJECTIVES` (the message names the valid ones).

    Examples
    --------
    >>> from walkbmi.bmi.robust import check_objective
    >>> check_objective("hinf")
    'hinf'
    >>> try:
    ...     check_objective("hoo")
    ... except ValueError as exc:
    ...     print(exc)
    unknown BMI objective 'hoo'; valid: rho, hinf, h2
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown BMI objective {objective!r}; valid: {', '.join(OBJECTIVES)}")
    return objective


def performance_matrix(weight, n: int = 21) -> np.ndarray:
    """``C = diag(c)``: the performance output ``y = C z`` of the section error ``z``.

    Parameters
    ----------
    weight : float or array_like, shape (n,)
        ``c``: one weight for the whole section error, or one per section coordinate
        (:mod:`walkbmi.poincare.section`: 10 angles, rad, then 11 rates, rad/s). Each must be
        finite and positive.
    n : int
        The section's dimension.

    Returns
    -------
    numpy.ndarray, shape (n, n)

    Raises
    ------
    ValueError
        For a non-positive or non-finite weight, or a vector of the wrong length.

    Examples
    --------
    >>> from walkbmi.bmi.robust import performance_matrix
    >>> performance_matrix(2.0, n=3)
    array([[2., 0., 0.],
           [0., 2., 0.],
           [0., 0., 2.]])
    >>> try:
    ...     performance_matrix(0.0)
    ... except ValueError as exc:
    ...     print(exc)
    performance weight must be finite and > 0, got 0.0
    """
    c = np.asarray(weight, dtype=float)
    if c.ndim == 0:
        c = np.full(n, float(c))
    if c.shape != (n,):
        raise ValueError(f"performance weight must be a number or {n} numbers, got shape "
                         f"{c.shape}")
    if not np.all(np.isfinite(c) & (c > 0)):
        shown = weight if np.ndim(weight) == 0 else c[~(np.isfinite(c) & (c > 0))][0]
        raise ValueError(f"performance weight must be finite and > 0, got {shown}")
    return np.diag(c)


@dataclass
class RobustStepResult:
    """The result of one robust BMI step (:func:`robust_step`).

    Parameters
    ----------
    dxi : ndarray, shape (p,)
        The step in the controller parameters.
    objective : str
        ``"hinf"`` or ``"h2"``.
    bound : float
        The norm the LMIs certify for the first-order model ``(Ahat, Bhat)`` at ``dxi``.
    bound_start : float
        The certified bound at ``dxi = 0`` (the first P-block's).
    norm_predicted : float
        The true norm of the first-order model at ``dxi`` (:mod:`walkbmi.bmi.norms`).
    rho_predicted : float
        The spectral radius of ``Ahat``.
    rho_bound : float
        ``r``: the Lyapunov condition kept ``rho(Ahat) <= r``.
    eta : float
        The bound ``|dxi|^2 <= eta``.
    P : ndarray, shape (n, n)
        The certificate of the last alternation (balanced, scaled coordinates).
    sdp_seconds : float
        Time spent in the SDP solvers.
    alternations : int
        P/dxi alternations done.
    status : str
        The last SDP's solver status.

    Examples
    --------
    >>> from walkbmi.bmi.robust import robust_step
    >>> Abar = np.zeros((1, 1, 1))
    >>> Abar[0, 0, 0] = -1.0                      # the parameter moves the pole
    >>> step = robust_step([[0.9]], Abar, [[1.0]], np.zeros((1, 1, 1)), eta_max=0.09,
    ...                    rho_bound=0.95, kappa=None)
    >>> round(step.bound_start, 3), round(step.norm_predicted, 3), round(step.rho_predicted, 3)
    (10.0, 2.5, 0.6)
    """

    dxi: np.ndarray
    objective: str
    bound: float
    bound_start: float
    norm_predicted: float
    rho_predicted: float
    rho_bound: float
    eta: float
    P: np.ndarray
    sdp_seconds: float
    alternations: int
    status: str


#: strictness of the robust LMIs in the step's balanced, scaled coordinates (where the start's
#: norm is 1): well above the solvers' feasibility tolerance, so that :func:`certified_bound`
#: confirms what they return
LMI_MARGIN = 1e-7

def _sym(M):
    return (M + M.T) / 2


def hinf_certificate(A, B, C, margin=LMI_MARGIN):
    """The P-block of the H-infinity step: ``min gamma`` over P of the bounded-real LMI.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    margin : float
        Strictness of the LMI (``>= margin I``).

    Returns
    -------
    P : numpy.ndarray, shape (n, n)
        The certificate (symmetric positive definite).
    gamma : float
        The certified bound: ``|C (zI - A)^-1 B|_inf <= gamma``.
    seconds : float
        Solver time.
    status : str

    Raises
    ------
    walkbmi.bmi.BMIError
        If the SDP fails (e.g. A not stable: no P exists).

    Examples
    --------
    The certified bound of a random stable system is its true norm, to the solver's accuracy:

    >>> from walkbmi.bmi.norms import hinf_norm
    >>> from walkbmi.bmi.robust import hinf_certificate
    >>> rng = np.random.default_rng(0)
    >>> A = rng.normal(size=(4, 4))
    >>> A *= 0.8 / max(abs(np.linalg.eigvals(A)))
    >>> B, C = rng.normal(size=(4, 1)), np.eye(4)
    >>> P, gamma, _, _ = hinf_certificate(A, B, C)
    >>> bool(hinf_norm(A, B, C) <= gamma <= 1.001 * hinf_norm(A, B, C))
    True
    """
    import cvxpy as cp

    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    n, m = B.shape
    P = cp.Variable((n, n), symmetric=True)
    mu = cp.Variable()
    M = cp.bmat([[P - C.T @ C, np.zeros((n, m)), (P @ A).T],
                 [np.zeros((m, n)), mu * np.eye(m), (P @ B).T],
                 [P @ A, P @ B, P]])
    prob = cp.Problem(cp.Minimize(mu), [_sym(M) >> margin * np.eye(2 * n + m)])
    seconds, status = solve_sdp(prob, mu, "bounded-real P-block")
    return _sym(np.asarray(P.value)), float(np.sqrt(max(mu.value, 0.0))), seconds, status


def h2_certificate(A, B, C, slack=D.norm_slack):
    """The P-block of the H2 step: ``P = (A / s)^T P (A / s) + C^T C + e I``,
    ``s = 1 - slack (1 - rho(A))``, ``e = slack |C|^2 / 100``.

    For ``slack = 0`` P is the observability Gramian (the tight certificate, no room). For
    ``rho(A) < s < 1`` it is larger: ``P - C^T C - A^T P A = (1 - s^2)(P - C^T C) + s^2 e I``,
    room for the dxi-block to move A in proportion to how A acts (as the rho step's W-block
    keeps ``delta``; ``e`` makes it definite where A is singular), at the price of a certified
    bound above the true norm.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Stable.
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    slack : float
        In [0, 1): how far ``s`` sits from 1 towards ``rho(A)``.

    Returns
    -------
    P : numpy.ndarray, shape (n, n)
    bound : float
        ``sqrt(trace(B^T P B)) >= |C (zI - A)^-1 B|_2``.

    Raises
    ------
    BMIError
        If A is not stable (:class:`walkbmi.bmi.BMIError`).

    Examples
    --------
    >>> from walkbmi.bmi.norms import h2_norm
    >>> from walkbmi.bmi.robust import h2_certificate
    >>> A, B, C = np.array([[0.6]]), np.array([[1.0]]), np.array([[1.0]])
    >>> P, bound = h2_certificate(A, B, C, slack=0.0)
    >>> round(bound, 6) == round(h2_norm(A, B, C), 6)
    True
    >>> bool(h2_certificate(A, B, C, slack=0.5)[1] > bound)
    True
    """
    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    rho = float(np.abs(np.linalg.eigvals(A)).max())
    if rho >= 1:
        raise BMIError("H2 certificate: the first-order model is not stable")
    s = 1.0 - slack * (1.0 - rho)
    e = slack * np.linalg.norm(C, 2) ** 2 / 100
    P = _sym(sla.solve_discrete_lyapunov((A / s).T, C.T @ C + e * np.eye(A.shape[0])))
    return P, float(np.sqrt(max(np.trace(B.T @ P @ B), 0.0)))


def certified_bound(objective, P, A, B, C) -> float:
    """The norm bound that ``P`` proves for ``(A, B, C)`` (exact for the given P).

    H-infinity: with ``Q = P - C^T C - A^T P A > 0`` the bounded-real LMI holds for every
    ``gamma^2 > lambda_max(B^T P B + B^T P A Q^-1 A^T P B)`` (its Schur complements); H2: with
    ``Q >= 0``, ``sqrt(trace(B^T P B))``. ``inf`` when P proves nothing (``Q`` not definite).
    The SDPs' own values agree to their tolerance; this one does not depend on it.

    Parameters
    ----------
    objective : {"hinf", "h2"}
    P : array_like, shape (n, n)
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)

    Returns
    -------
    float

    Examples
    --------
    >>> from walkbmi.bmi.norms import hinf_norm
    >>> from walkbmi.bmi.robust import certified_bound, hinf_certificate
    >>> A, B, C = np.array([[0.5, 0.3], [0.0, 0.7]]), np.ones((2, 1)), np.eye(2)
    >>> P, _, _, _ = hinf_certificate(A, B, C)
    >>> bound = certified_bound("hinf", P, A, B, C)
    >>> bool(hinf_norm(A, B, C) <= bound <= 1.001 * hinf_norm(A, B, C))
    True
    >>> certified_bound("hinf", 0.1 * P, A, B, C)       # too small a P proves nothing
    inf
    """
    P, A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (P, A, B, C))
    Q = _sym(P - C.T @ C - A.T @ P @ A)
    tol = -1e-12 * np.abs(P).max()
    if np.linalg.eigvalsh(_sym(P)).min() <= 0 or np.linalg.eigvalsh(Q).min() < tol:
        return float("inf")
    if objective == "h2":
        return float(np.sqrt(max(np.trace(B.T @ P @ B), 0.0)))
    if np.linalg.eigvalsh(Q).min() <= 0:
        return float("inf")
    PB = P @ B
    X = _sym(B.T @ PB + (A.T @ PB).T @ np.linalg.solve(Q, A.T @ PB))
    return float(np.sqrt(max(np.linalg.eigvalsh(X).max(), 0.0)))


def _dxi_block(objective, A, Abar, B, Bbar, C, P, W, r, w, eta_max, bound0, margin,
               decoupling, kappa, gains, mu):
    """The SDP in (dxi, norm^2, eta) for fixed P and W (module doc). Returns
    (dxi, bound, eta, seconds, status)."""
    import cvxpy as cp

    n, _, p = Abar.shape
    m = B.shape[1]
    dxi, nu, eta = cp.Variable(p), cp.Variable(), cp.Variable()
    Ahat = A + cp.reshape(Abar.reshape(n * n, p) @ dxi, (n, n), order="C")
    Bhat = B + cp.reshape(Bbar.reshape(n * m, p) @ dxi, (n, m), order="C")
    PA, PB = P @ Ahat, P @ Bhat
    cons = [cp.sum_squares(dxi) <= eta, eta <= eta_max]
    margin = margin * max(1.0, float(np.linalg.eigvalsh(P).max()))  # relative to P's scale
    if objective == "hinf":
        M = cp.bmat([[P - C.T @ C, np.zeros((n, m)), PA.T],
                     [np.zeros((m, n)), nu * np.eye(m), PB.T],
                     [PA, PB, P]])
        cons.append(_sym(M) >> margin * np.eye(2 * n + m))
    else:
        L = np.linalg.cholesky(P).T  # P = L^T L: trace(Bhat^T P Bhat) = |L Bhat|_F^2
        M = cp.bmat([[P - C.T @ C, PA.T], [PA, P]])
        cons += [_sym(M) >> margin * np.eye(2 * n), cp.sum_squares(L @ Bhat) <= nu]
    cons.append(lyapunov_lmi(A, Abar, W, dxi, r ** 2, margin))  # (20): rho <= r
    if decoupling:
        cons += _decoupling_cones(dxi, decoupling, kappa)
    cost = nu / bound0 ** 2 + eta / w
    if gains is not None:
        c, Rg = gains
        cost = cost + mu * cp.sum_squares(c + Rg @ dxi)
    seconds, status = solve_sdp(cp.Problem(cp.Minimize(cost), cons), dxi,
                                f"{objective} dxi-block")
    return (np.asarray(dxi.value), float(np.sqrt(max(nu.value, 0.0))), float(eta.value),
            seconds, status)


def _lyapunov_within(Ahat, r, delta):
    """W with ``Ahat W Ahat^T <= r^2 W`` (strictly): the Lyapunov W of :func:`lyapunov_W` at
    the margin ``r - rho(Ahat)`` (at least ``delta``)."""
    rho = float(np.abs(np.linalg.eigvals(Ahat)).max())
    W, _ = lyapunov_W(Ahat, max(r - rho, min(delta, 1e-6)))
    return W


def _scaled(A, B, C, norm, Abar=None, Bbar=None):
    """The step's coordinates: balanced (``z = S z_b``, :func:`walkbmi.bmi.step.balance_scale`)
    and scaled so that ``norm`` (the start's true norm) becomes 1 (the norms are linear in B and
    in C). Returns ``(Ab, Bb, Cb, Abarb, Bbarb, unscale)``; ``unscale`` turns a norm of the
    scaled problem back into the caller's units."""
    s = balance_scale(A)
    Ab = A * s[None, :] / s[:, None]
    Abarb = None if Abar is None else Abar * s[None, :, None] / s[:, None, None]
    Cb = C * s[None, :]
    cn = np.linalg.norm(Cb, 2)
    Cb = Cb / cn
    beta = norm / cn
    Bb = B / s[:, None] / beta
    Bbarb = None if Bbar is None else Bbar / s[:, None, None] / beta
    return Ab, Bb, Cb, Abarb, Bbarb, beta * cn


def certify(objective, A, B, C) -> float:
    """The bound an LMI certificate proves for ``(A, B, C)``, computed as the robust step does.

    On the raw section coordinates the SDP's P is too ill-scaled to prove anything
    (:func:`certified_bound` of it is often inf); in the step's balanced, scaled coordinates it
    is tight.

    Parameters
    ----------
    objective : {"hinf", "h2"}
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)

    Returns
    -------
    float
        The certified bound in the caller's units (``inf`` if A is not stable).

    Raises
    ------
    ValueError
        For an objective other than ``"hinf"`` or ``"h2"``.
    walkbmi.bmi.BMIError
        If the certificate's SDP fails with every solver.

    Examples
    --------
    >>> from walkbmi.bmi.norms import hinf_norm
    >>> from walkbmi.bmi.robust import certify
    >>> A, B, C = np.diag([0.9, 0.5]), np.ones((2, 1)), np.eye(2)
    >>> round(certify("hinf", A, B, C), 4), round(hinf_norm(A, B, C), 4)
    (10.198, 10.198)
    """
    objective = check_objective(objective)
    if objective not in NORMS:
        raise ValueError(f"certify bounds hinf or h2, not {objective!r}")
    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    norm = NORMS[objective](A, B, C)
    if not np.isfinite(norm):
        return float("inf")
    Ab, Bb, Cb, _, _, unscale = _scaled(A, B, C, norm)
    P = (hinf_certificate(Ab, Bb, Cb)[0] if objective == "hinf"
         else h2_certificate(Ab, Bb, Cb)[0])
    return unscale * certified_bound(objective, P, Ab, Bb, Cb)


def robust_step(A, Abar, B, Bbar, objective="hinf", weight=D.performance_weight, rho_bound=None,
                w=D.w, eta_max=D.eta_max, max_alternations=D.robust_alternations, tol=D.tol,
                delta=D.delta, decoupling=None, kappa=D.kappa, gains=None, mu=D.mu,
                margin=LMI_MARGIN, slack=D.norm_slack) -> RobustStepResult:
    """Lower the H-infinity or H2 norm of the linearized disturbed map (module doc).

    Parameters
    ----------
    A : array_like, shape (n, n)
        ``dP/dx`` at the current xi.
    Abar : array_like, shape (n, n, p)
        ``dA/dxi``.
    B : array_like, shape (n, m)
        ``dP/dw``, the ground-height input (:meth:`walkbmi.poincare.PoincareJacobian.jacobians`).
    Bbar : array_like, shape (n, m, p)
        ``dB/dxi`` (:meth:`walkbmi.poincare.Sensitivity.compute_disturbance`).
    objective : {"hinf", "h2"}
    weight : float or array_like, shape (n,)
        The performance weight (:func:`performance_matrix`).
    rho_bound : float, optional
        The Lyapunov condition keeps ``rho(Ahat) <= max(rho_bound, rho(A) + delta)``; None:
        ``rho(A) + delta`` (rho may not grow).
    w : float
        Weight of the relative norm decrease against ``eta`` (as w of the rho step); > 0.
    eta_max : float
        Trust region ``|dxi|^2 <= eta_max``.
    max_alternations : int
        Most P/dxi alternations (:attr:`BMISettings.robust_alternations`).
    tol : float
        Stop when ``w`` times the cost improves by less than this.
    delta : float
        Margin of the Lyapunov condition's W-block.
    decoupling : list, optional
        Per-phase relative gains for the conditioning cones
        (:func:`walkbmi.bmi.conditioning.relative_gains`).
    kappa : float or None
        Bound of the conditioning cones.
    gains : tuple, optional
        ``(c, L)`` of :func:`walkbmi.bmi.conditioning.gain_deviation` for the gain penalty.
    mu : float
        Weight of the gain penalty.
    margin : float
        Strictness of the LMIs.
    slack : float
        The H2 P-block's room (:func:`h2_certificate`).

    Returns
    -------
    RobustStepResult

    Raises
    ------
    ValueError
        For an unknown or non-robust objective, a non-positive ``w`` or weight, non-finite
        sensitivities, or an unstable ``A``.
    walkbmi.bmi.BMIError
        If an SDP fails with every solver.

    Examples
    --------
    One parameter moves a pole at 0.9; the trust region allows a step of 0.3 (to 0.6), and
    the norm ``1 / (1 - a)`` falls from 10 to 2.5 (certified to the solver's accuracy):

    >>> from walkbmi.bmi.robust import robust_step
    >>> Abar = np.zeros((1, 1, 1))
    >>> Abar[0, 0, 0] = -1.0
    >>> step = robust_step([[0.9]], Abar, [[1.0]], np.zeros((1, 1, 1)), eta_max=0.09,
    ...                    rho_bound=0.95, kappa=None, w=1e3)
    >>> step.dxi.round(3), round(step.norm_predicted, 3), round(step.bound, 2)
    (array([0.3]), 2.5, 2.5)
    """
    objective = check_objective(objective)
    if objective not in NORMS:
        raise ValueError(f"robust_step minimizes hinf or h2, not {objective!r}")
    if not w > 0:
        raise ValueError(f"weight w must be positive, got {w}")
    A, B = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B))
    Abar, Bbar = np.asarray(Abar, dtype=float), np.asarray(Bbar, dtype=float)
    if not (np.all(np.isfinite(Abar)) and np.all(np.isfinite(Bbar))):
        raise ValueError("sensitivities A-bar, B-bar have non-finite entries")
    n = A.shape[0]
    C = performance_matrix(weight, n)
    norm = NORMS[objective]
    true0 = norm(A, B, C)
    rho_start = float(np.abs(np.linalg.eigvals(A)).max())
    if not np.isfinite(true0):
        raise ValueError(f"the {objective} norm needs a stable start (rho(A) = {rho_start:.4f} "
                         f">= 1): lower rho first (objective 'rho') and start from that design "
                         f"(walkbmi bmi --xi)")
    rho0 = float(np.abs(np.linalg.eigvals(A)).max())
    r = rho0 + delta if rho_bound is None else max(float(rho_bound), rho0 + delta)
    Ab, Bb, Cb, Abarb, Bbarb, unscale = _scaled(A, B, C, true0, Abar, Bbar)
    if gains is not None and mu > 0:
        gains = compress_least_squares(*gains)
    else:
        gains = None
    dxi = np.zeros(Abar.shape[2])
    best, bound0, sdp, status, it = None, None, 0.0, "?", 0
    for it in range(1, max_alternations + 1):
        Ahat, Bhat = Ab + Abarb @ dxi, Bb + Bbarb @ dxi
        if objective == "hinf":
            P, _, s_p, status = hinf_certificate(Ahat, Bhat, Cb, margin)
            sdp += s_p
        else:
            P, _ = h2_certificate(Ahat, Bhat, Cb, slack)
        if bound0 is None:
            bound0 = certified_bound(objective, P, Ahat, Bhat, Cb)
        W = _lyapunov_within(Ahat, r, delta)
        dxi, _, eta, s_d, status = _dxi_block(objective, Ab, Abarb, Bb, Bbarb, Cb, P, W, r,
                                              w, eta_max, bound0, margin, decoupling,
                                              kappa, gains, mu)
        sdp += s_d
        bound = certified_bound(objective, P, Ab + Abarb @ dxi, Bb + Bbarb @ dxi, Cb)
        if not np.isfinite(bound):  # the solver's answer misses the LMI: keep the last step
            if best is None:
                best = (w, np.zeros_like(dxi), bound0, 0.0, P)
            break
        obj = w * bound ** 2 / bound0 ** 2 + eta
        if gains is not None:
            obj += w * mu * float(np.sum((gains[0] + gains[1] @ dxi) ** 2))
        if best is not None and obj > best[0] - tol:
            if obj < best[0]:
                best = (obj, dxi, bound, eta, P)
            break
        best = (obj, dxi, bound, eta, P)
    _, dxi, bound, eta, P = best
    A1, B1 = A + Abar @ dxi, B + Bbar @ dxi
    return RobustStepResult(dxi, objective, bound * unscale, bound0 * unscale, norm(A1, B1, C),
                            float(np.abs(np.linalg.eigvals(A1)).max()), r, eta, P, sdp, it,
                            status)
