"""One BMI step (19)-(22) by alternating LMIs (cvxpy + Clarabel; PENBMI is not available).

    min  -w gamma + eta [+ w mu |c + L dxi|^2]
    s.t. [[W, Ahat W], [*, (1 - gamma) W]] >= margin I,   Ahat = A + sum_k Abar_k dxi_k   (20)
         [[I, dxi], [*, eta]] >= 0  (eta >= |dxi|^2),  eta <= eta_max                   (21)
         |dH_i E_i(s) (H_i E_i(s))^-1|_F <= kappa  at the orbit nodes s     (conditioning)
         lambda_max(W) = 1 (normalization: the LMI is homogeneous in W)

Two additions to the paper's problem, both convex in dxi, both optional:

* the conditioning cones of :mod:`walkbmi.bmi.conditioning` (a trust region in the metric in
  which the feedback actually changes; without them the first-order model (18) broke down after
  six iterations in the first run, as ``H E`` drifted towards singularity);
* a penalty ``mu |c + L dxi|^2`` on the linearized change of the feedback gains from xi0
  (:func:`walkbmi.bmi.conditioning.gain_deviation`): rho(A) alone can be bought with large
  gains, which amplify off-orbit transients.

Strictness of (20) is an explicit margin; (22) is the sign of gamma checked by the caller.

**Designing for the ground** (optional, ``contact``): the step also keeps the first-order
deviations of the admissibility conditions along a step (:class:`AdmissibilityTerms`, from
:class:`walkbmi.poincare.ContactLinearization`) within their margins for the design section
errors ``Z`` (the first section errors of perturbed walks, whose phase-2 start is where the
walks break the ground's limits). A condition ``g_j = value_j + (G_j + Gbar_j dxi) z`` keeps
``|(G_j + Gbar_j dxi) z_s| <= t value_j`` for every design error ``z_s``: linear in
``(dxi, t)``. ``t <= 1`` means every design error keeps every condition to first order; the
cost gains ``weight * max(t, 1)``, and ``gamma`` is kept at least the start's
(``1 - (rho(A) + delta)^2``), so admissibility is not bought with rho and gamma is what the
cost improves once ``t <= 1``. ``admissible_radius = 1 / t``: how far the design errors could
be scaled and still keep every condition to first order.

Why the design errors and not the whole invariant ellipsoid ``{z_b^T W^-1 z_b <= r^2}`` of the
rho certificate (the cone ``r |L^T D (G_j + Gbar_j dxi)| <= value_j``): that ellipsoid is very
elongated, and on the packaged orbit the one through the design errors is 230 times larger than
the one the rows admit at xi0; those cones asked for the impossible, and the steps they made
lowered the screen's success. The design errors are the points of it the walks actually meet.

The product Ahat W is bilinear in (dxi, W). We alternate two convex blocks:

* W-block: with dxi fixed, the best W solves ``Ahat W Ahat^T <= (1 - gamma) W``; we take the
  discrete Lyapunov solution for ``Ahat / (rho(Ahat) + delta)`` (closed form), which attains
  ``gamma = 1 - (rho(Ahat) + delta)^2``, within ``delta`` of the supremum ``1 - rho(Ahat)^2``;
* dxi-block: with W fixed, (20)-(21) is an LMI in (dxi, gamma, eta): one SDP, posed after the
  congruence by W's Cholesky factor (``[[I, Y], [Y^T, (1 - gamma) I]] >= 0``,
  ``Y = L^-1 Ahat L``), the same constraint without W's condition number.

Convergence property: every dxi-block starts feasible at the previous dxi (so no step can make
the objective worse than the previous block's value, up to the W-block's margin ``delta``), and
the alternation stops when the objective improves by less than ``tol`` (in units of
``-w gamma + eta``: 2 with w = 1000 means gamma gains less than 2e-3): a partial optimum of
the BMI (no block can improve), the guarantee of alternating methods; unlike the inner convex
approximation of Tran Dinh et al. it does not certify a KKT point. gamma may be negative at an
unstable start (rho(A) > 1), and is required positive only for success. A failed or
infeasible SDP raises :class:`BMIError` with the solvers' statuses, never a silent zero step.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from walkbmi.bmi.settings import BMI_DEFAULTS as D


class BMIError(RuntimeError):
    """An SDP of the BMI step failed or was infeasible (the message has the solvers' statuses).

    Examples
    --------
    >>> from walkbmi.bmi import BMIError
    >>> issubclass(BMIError, RuntimeError)
    True
    """


@dataclass
class AdmissibilityTerms:
    """First-order admissibility rows for the BMI step (see the module doc).

    Parameters
    ----------
    value : ndarray, shape (m,)
        Each condition's margin on the orbit (its physical unit).
    G : ndarray, shape (m, n)
        Its gradient in the section coordinates at the current xi.
    Gbar : ndarray, shape (m, n, p)
        The gradients' derivatives with respect to xi.
    Z : ndarray, shape (n, k)
        Design section errors, in the coordinates of A (not balanced).
    weight : float
        Weight of ``max(t, 1)`` in the cost.
    labels : list of str, optional
        What each row is, for the reports.

    Examples
    --------
    >>> from walkbmi.bmi.step import AdmissibilityTerms
    >>> t = AdmissibilityTerms(np.ones(2), np.zeros((2, 3)), np.zeros((2, 3, 4)), np.eye(3))
    >>> t.value.shape, t.weight
    ((2,), 1.0)
    """

    value: np.ndarray
    G: np.ndarray
    Gbar: np.ndarray
    Z: np.ndarray
    weight: float = D.admissibility_weight
    labels: list = None


def _admissibility_constraints(dxi, t, terms, rows):
    """``|(G_j + Gbar_j dxi) z_s| <= t value_j`` for the ``rows`` most binding conditions at
    ``dxi = 0`` and every design error ``z_s`` (see the module doc)."""
    a = terms.G @ terms.Z  # (m, k)
    need = np.max(np.abs(a), axis=1) / terms.value
    keep = np.argsort(-need)[:rows]
    B = np.einsum("jnp,nk->jkp", terms.Gbar[keep], terms.Z)  # (r, k, p)
    r, k, p = B.shape
    dev = a[keep].ravel() + B.reshape(r * k, p) @ dxi
    bound = np.repeat(terms.value[keep], k)
    return [dev <= bound * t, -dev <= bound * t, t >= 0]


def admissible_radius(terms, dxi) -> float:
    """``1 / t`` at ``dxi`` over every row: how far the design errors could be scaled and keep
    every condition to first order (>= 1: they do)."""
    g = terms.G + np.einsum("jnk,k->jn", terms.Gbar, dxi)
    t = float(np.max(np.abs(g @ terms.Z).max(axis=1) / terms.value))
    return 1.0 / t


@dataclass
class StepResult:
    """The result of one BMI step (:func:`bmi_step`).

    Parameters
    ----------
    dxi : ndarray, shape (p,)
        The step in the controller parameters.
    gamma : float
        The certified decrease: ``rho(Ahat)^2 <= 1 - gamma`` for ``Ahat = A + Abar dxi``.
    eta : float
        The bound ``|dxi|^2 <= eta`` (at most ``eta_max``).
    W : ndarray, shape (n, n)
        The Lyapunov matrix of the last alternation, in the balanced coordinates of
        :func:`balance`.
    rho_predicted : float
        The spectral radius of the first-order model ``A + Abar dxi``.
    sdp_seconds : float
        Time spent in the SDP solvers.
    alternations : int
        W/dxi alternations done.
    status : str
        The last SDP's solver status.
    admissible_radius : float or None
        With ``contact``: ``1 / t`` at the step (>= 1: every design section error keeps every
        admissibility condition to first order).
    admissible_radius_start : float or None
        The same at the step's start (dxi = 0, its Lyapunov W).

    Examples
    --------
    >>> from walkbmi.bmi import bmi_step
    >>> step = bmi_step(np.diag([1.2, 0.5]), np.eye(2)[:, :, None] * [[-1.0], [0.0]],
    ...                 eta_max=0.25, kappa=None, mu=0.0)
    >>> step.dxi.round(3), round(step.rho_predicted, 3), step.status
    (array([0.5]), 0.7, 'optimal')
    """
    dxi: np.ndarray
    gamma: float
    eta: float
    W: np.ndarray
    rho_predicted: float
    sdp_seconds: float
    alternations: int
    status: str
    admissible_radius: float | None = None
    admissible_radius_start: float | None = None


def lyapunov_W(A, delta=D.delta):
    """The W-block: W > 0 with ``A W A^T <= (rho(A) + delta)^2 W`` (discrete Lyapunov).

    Parameters
    ----------
    A : ndarray, shape (n, n)
        The (predicted) Jacobian.
    delta : float
        Margin over the spectral radius (the LMI (20) needs a strict inequality).

    Returns
    -------
    W : ndarray, shape (n, n)
        Symmetric positive definite, scaled to ``lambda_max(W) = 1``.
    rho : float
        The spectral radius of ``A``.

    Examples
    --------
    >>> from walkbmi.bmi import lyapunov_W
    >>> A = np.array([[0.9, 0.5], [0.0, 0.3]])
    >>> W, rho = lyapunov_W(A, delta=1e-3)
    >>> rho, round(float(np.linalg.eigvalsh(W).max()), 6)
    (0.9, 1.0)
    >>> bool(np.all(np.linalg.eigvalsh((0.901 ** 2) * W - A @ W @ A.T) >= -1e-12))
    True
    """
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    As = A / (rho + delta)
    W = sla.solve_discrete_lyapunov(As, np.eye(A.shape[0]))
    W = 0.5 * (W + W.T)
    W /= np.linalg.eigvalsh(W).max()
    return W, rho


def balance(A, Abar):
    """Diagonal similarity ``D^-1 A D`` (and ``D^-1 Abar_k D``) that balances A's rows and columns.

    The section coordinates mix angles and rates, and an unbalanced A makes the LMIs badly
    conditioned. Eigenvalues, and so the BMI's meaning, are unchanged.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        The Jacobian.
    Abar : ndarray, shape (n, n, p)
        Its sensitivity to the parameters.

    Returns
    -------
    A : ndarray, shape (n, n)
        ``D^-1 A D``.
    Abar : ndarray, shape (n, n, p)
        ``D^-1 Abar_k D`` for every k.

    Examples
    --------
    >>> from walkbmi.bmi import balance
    >>> A = np.array([[1.0, 100.0], [0.01, 1.0]])
    >>> Ab, Abar_b = balance(A, np.ones((2, 2, 1)))
    >>> Ab.round(4)
    array([[1.    , 1.5625],
           [0.64  , 1.    ]])
    >>> bool(np.allclose(np.linalg.eigvals(Ab), np.linalg.eigvals(A)))
    True
    """
    scale = balance_scale(A)
    Di = 1.0 / scale
    return (Di[:, None] * A * scale[None, :],
            Di[:, None, None] * Abar * scale[None, :, None])


def balance_scale(A) -> np.ndarray:
    """The diagonal ``D`` of :func:`balance` (``z = D z_b``)."""
    _, (scale, _) = sla.matrix_balance(A, permute=False, separate=True)
    return scale


def _decoupling_cones(dxi, decoupling, kappa):
    """``|dH_i C_s|_F <= kappa`` for every node s (see :mod:`walkbmi.bmi.conditioning`), as one
    column-norm constraint per phase: ``vec(dH C_s) = (C_s^T kron I) vec(dH)``."""
    import cvxpy as cp

    cons = []
    for off, rows, C in decoupling:
        n_s, n_c, _ = C.shape
        G = np.concatenate([np.kron(Cs.T, np.eye(rows)) for Cs in C])  # (n_s rows^2, rows n_c)
        X = cp.reshape(G @ dxi[off:off + rows * n_c], (rows * rows, n_s), order="F")
        cons.append(cp.norm(X, 2, axis=0) <= kappa)
    return cons


def lyapunov_lmi(A, Abar, W, dxi, scale, margin=D.margin):
    """The Lyapunov condition (20) for fixed W as a cvxpy constraint, affine in ``dxi``.

    ``[[W, Ahat W], [*, scale W]] >= 0`` is posed after the congruence ``diag(L^-1, L^-1)``,
    ``W = L L^T``: ``[[I, Y], [Y^T, scale I]] >= margin I`` with ``Y = L^-1 Ahat L``. The same
    set of (dxi, scale), without W's condition number (1e4-4e5 on the orbits here): Clarabel
    then solves to "optimal" and gives the same step on 1 or 2 threads and with either
    factorization, where in W's coordinates it stopped "inaccurate" and the steps differed by
    5e-4 of gamma (measured on the human-like hard case's first SDP).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    Abar : ndarray, shape (n, n, p)
        ``Ahat = A + Abar @ dxi``.
    W : ndarray, shape (n, n)
        Symmetric positive definite (:func:`lyapunov_W`).
    dxi : cvxpy.Variable, shape (p,)
    scale : cvxpy expression or float
        ``1 - gamma`` (the rho objective) or ``r^2`` (a bound rho <= r).
    margin : float
        Strictness of the inequality.

    Returns
    -------
    cvxpy.Constraint

    Examples
    --------
    >>> import cvxpy as cp
    >>> from walkbmi.bmi import lyapunov_lmi
    >>> dxi = cp.Variable(1)
    >>> Abar = np.zeros((1, 1, 1)); Abar[0, 0, 0] = 1.0
    >>> prob = cp.Problem(cp.Minimize(dxi[0]), [lyapunov_lmi(np.eye(1), Abar, np.eye(1), dxi,
    ...                                                       0.25, 0.0)])
    >>> round(prob.solve(solver="CLARABEL"), 4)          # |1 + dxi| <= 0.5
    -1.5
    """
    import cvxpy as cp

    n, _, p = Abar.shape
    L = np.linalg.cholesky(W)
    Y0 = sla.solve_triangular(L, A @ L, lower=True)
    Ybar = sla.solve_triangular(L, np.einsum("ijk,jl->ilk", Abar, L).reshape(n, n * p),
                                lower=True).reshape(n * n, p)
    Y = Y0 + cp.reshape(Ybar @ dxi, (n, n), order="C")
    I = np.eye(n)
    M = cp.bmat([[I, Y], [Y.T, scale * I]])
    return (M + M.T) / 2 >> margin * np.eye(2 * n)


def dxi_block(A, Abar, W, w, eta_max, margin=D.margin, solver="CLARABEL", decoupling=None,
              kappa=D.kappa, gains=None, mu=D.mu, contact=None,
              contact_rows=D.admissibility_rows, gamma_floor=None):
    """The LMI in (dxi, gamma, eta) for fixed W. Returns (dxi, gamma, eta, seconds, status).

    ``decoupling``: the per-phase relative gains of :func:`walkbmi.bmi.conditioning.relative_gains`;
    when given, each step keeps ``|dH E (H E)^-1|_F <= kappa`` along the orbit. ``contact``: an
    :class:`AdmissibilityTerms` adds the admissibility constraints and the cost
    ``weight * max(t, 1)`` (module doc); ``gamma_floor`` keeps
    ``gamma`` at least that (the start's), so admissibility is not bought with rho."""
    import cvxpy as cp

    dxi = cp.Variable(Abar.shape[2])
    gamma = cp.Variable()
    eta = cp.Variable()
    # (21) by the Schur complement is |dxi|^2 <= eta: a second-order cone (a 276x276 PSD block
    # would say the same at far greater cost)
    cons = [lyapunov_lmi(A, Abar, W, dxi, 1 - gamma, margin), cp.sum_squares(dxi) <= eta,
            eta <= eta_max, gamma <= 1]
    if decoupling:
        cons += _decoupling_cones(dxi, decoupling, kappa)
    objective = -gamma + eta / w  # (19) divided by w: better scaled
    if contact is not None:
        t = cp.Variable()
        cons += _admissibility_constraints(dxi, t, contact, contact_rows)
        objective = objective + contact.weight * cp.maximum(t, 1)
        if gamma_floor is not None:
            cons.append(gamma >= gamma_floor)
    if gains is not None and mu > 0:
        c, R = gains  # compressed by compress_least_squares
        objective = objective + mu * cp.sum_squares(c + R @ dxi)
    seconds, status = solve_sdp(cp.Problem(cp.Minimize(objective), cons), dxi, "W fixed block",
                                solver)
    return np.asarray(dxi.value), float(gamma.value), float(eta.value), seconds, status


#: the solvers :func:`solve_sdp` tries, in order, with their options
SDP_ATTEMPTS = [("CLARABEL", {"direct_solve_method": "faer", "max_threads": 1}),
                ("CLARABEL", {"direct_solve_method": "qdldl"}),
                ("SCS", {"eps": 1e-7, "max_iters": 20000})]


def solve_sdp(prob, value, what, solver="CLARABEL"):
    """Solve ``prob`` with the first solver that succeeds; (seconds, status).

    The solvers are :data:`SDP_ATTEMPTS` (``solver`` in place of Clarabel's name): Clarabel with
    its faer factorization on **one thread**, since on these small, dense KKT systems faer's
    threads cost more than they give (the hard case's first SDP, 2 cores: 2.3 s on one thread,
    5.1 s on two); then QDLDL; SCS (first-order) last. Success: an optimal (or
    optimal-inaccurate) status and a value for ``value``. Every SDP of the BMI steps goes
    through here.

    Raises
    ------
    BMIError
        Naming ``what`` and each solver's status or error, if none succeeds.
    """
    attempts = [(solver if name == "CLARABEL" else name, options)
                for name, options in SDP_ATTEMPTS]
    errors = []
    t0 = time.perf_counter()
    for name, options in attempts:
        try:
            prob.solve(solver=name, **options)
            if prob.status in ("optimal", "optimal_inaccurate") and value.value is not None:
                return time.perf_counter() - t0, prob.status
            errors.append(f"{name}{options or ''}: status {prob.status}")
        except Exception as exc:  # noqa: BLE001 - solver errors and unknown options alike
            errors.append(f"{name}{options or ''}: {exc}")
    raise BMIError(f"SDP failed ({what}): " + "; ".join(errors))


def compress_least_squares(c, L):
    """``(c', R)`` with ``|c + L x|^2 = |c' + R x|^2 + const`` and R square (p x p): the
    thousands of rows of the gain penalty become p = 275 (Cholesky of the Gram matrix, with a
    relative ridge of 1e-12 for rank deficiency)."""
    G = L.T @ L
    G[np.diag_indices_from(G)] += 1e-12 * np.trace(G) / len(G)
    U = np.linalg.cholesky(G).T  # G = U^T U
    return np.linalg.solve(U.T, L.T @ c), U


def bmi_step(A, Abar, w=D.w, eta_max=D.eta_max, max_alternations=D.max_alternations, tol=D.tol,
             delta=D.delta, decoupling=None, kappa=D.kappa, gains=None, mu=D.mu,
             contact=None) -> StepResult:
    """Solve (19)-(22) locally by alternating the W and dxi blocks (see module docstring).

    The defaults are :data:`walkbmi.bmi.settings.BMI_DEFAULTS`. The gain penalty acts only
    when ``gains`` (:func:`walkbmi.bmi.conditioning.gain_deviation`) is given, the
    conditioning cones only when ``decoupling`` is.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        The Jacobian A(xi) of the Poincare map at the current xi.
    Abar : ndarray, shape (n, n, p)
        Its sensitivity: the first-order model (18) is ``Ahat = A + Abar @ dxi``.
    w : float
        Weight of -gamma against eta in the cost (19); must be positive.
    eta_max : float
        Trust region ``|dxi|^2 <= eta_max``.
    max_alternations : int
        Most W/dxi alternations.
    tol : float
        Stop when the objective improves by less than this.
    delta : float
        Margin of the W-block (:func:`lyapunov_W`).
    decoupling : list, optional
        Per-phase relative gains (:func:`walkbmi.bmi.conditioning.relative_gains`) for the
        conditioning cones.
    kappa : float or None
        Bound of the conditioning cones.
    gains : tuple, optional
        ``(c, L)`` of :func:`walkbmi.bmi.conditioning.gain_deviation` for the gain penalty.
    mu : float
        Weight of the gain penalty.
    contact : AdmissibilityTerms, optional
        First-order admissibility rows in the section coordinates of ``A``: the step keeps them
        within their margins for the design section errors (module doc).

    Returns
    -------
    StepResult
        The step, its certificate (gamma, W) and the predicted spectral radius.

    Raises
    ------
    ValueError
        If ``w`` is not positive or ``Abar`` has non-finite entries.
    BMIError
        If an SDP fails with every solver.

    Examples
    --------
    One parameter lowers the unstable eigenvalue 1.2; the trust region allows a step of 0.5:

    >>> from walkbmi.bmi import bmi_step
    >>> Abar = np.zeros((2, 2, 1))
    >>> Abar[0, 0, 0] = -1.0
    >>> step = bmi_step(np.diag([1.2, 0.5]), Abar, eta_max=0.25, kappa=None, mu=0.0)
    >>> step.dxi.round(3), round(step.rho_predicted, 3), round(step.eta, 3)
    (array([0.5]), 0.7, 0.25)
    """
    if not w > 0:
        raise ValueError(f"weight w must be positive, got {w}")
    if not np.all(np.isfinite(Abar)):
        raise ValueError("sensitivity A-bar has non-finite entries")
    A, Abar = balance(A, Abar)
    penalized = gains is not None and mu > 0
    if penalized:
        gains = compress_least_squares(*gains)  # (objective values shift by a constant)
    dxi = np.zeros(Abar.shape[2])
    best = None
    sdp_seconds = 0.0
    status = "?"
    gamma_floor = radius_start = None
    for it in range(1, max_alternations + 1):
        Ahat = A + Abar @ dxi
        W, _ = lyapunov_W(Ahat, delta)
        if contact is not None and it == 1:  # the start's certificate: not to be lost
            rho0 = float(np.max(np.abs(np.linalg.eigvals(A))))
            gamma_floor = 1 - (rho0 + delta) ** 2 - 1e-6
            radius_start = admissible_radius(contact, dxi)
        dxi, gamma, eta, s, status = dxi_block(A, Abar, W, w, eta_max, decoupling=decoupling,
                                                    kappa=kappa, gains=gains, mu=mu,
                                                    contact=contact,
                                                    gamma_floor=gamma_floor)
        sdp_seconds += s
        obj = -w * gamma + eta
        if penalized:
            obj += w * mu * float(np.sum((gains[0] + gains[1] @ dxi) ** 2))
        if contact is not None:
            obj += w * contact.weight * max(1.0 / admissible_radius(contact, dxi), 1.0)
        if best is not None and obj > best[0] - tol:
            if obj < best[0]:
                best = (obj, dxi, gamma, eta, W)
            break
        best = (obj, dxi, gamma, eta, W)
    _, dxi, gamma, eta, W = best
    rho_pred = float(np.max(np.abs(np.linalg.eigvals(A + Abar @ dxi))))
    radius = admissible_radius(contact, dxi) if contact is not None else None
    return StepResult(dxi, gamma, eta, W, rho_pred, sdp_seconds, it, status, radius,
                      radius_start)
