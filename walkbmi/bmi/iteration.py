"""The iterative BMI algorithm (23) with a trust region, checkpoints, and the Theorem 1 check.

Iteration l: sensitivity (A, A-bar) at xi^l -> BMI step (:func:`walkbmi.bmi.step.bmi_step`)
-> xi^{l+1} = xi^l + dxi -> the true A(xi^{l+1}). The orbit is invariant (Assumption 3), so the
true A is recomputed on the same orbit; no re-polishing is needed (the invariance error is
measured by ``walkbmi orbit``). The first-order model (18) is trusted only within
``|dxi|^2 <= eta_max``: a step whose true spectral radius is not below the current one is
rejected and eta_max halved (the paper's algorithm stops instead; rejected steps are recorded);
a step that does at least half as well as predicted doubles it (up to ``eta_cap``).

Each accepted iteration is checkpointed to ``<dir>/bmi_checkpoint.npz`` (xi, rho, predicted rho,
gamma, eta, seconds, the Ahat^l in section coordinates for Theorem 1, and the Lyapunov W^l in
the balanced coordinates of that step, see :func:`walkbmi.bmi.step.balance`); :func:`run_bmi`
resumes from it.

**Objectives.** ``objective="rho"`` (the default) is the paper's: lower rho(A) to
``rho_target``. ``"hinf"`` and ``"h2"`` lower the H-infinity or H2 norm from the ground-height
sequence to the section error (:mod:`walkbmi.bmi.robust`) with the same trust region,
conditioning cones, gain penalty, screen and checkpoints; ``rho_target`` is then the bound of
the Lyapunov condition: rho may not exceed it, or, while above it, grow. A step is accepted
when the norm on the true linearization (A and B recomputed at the new xi) falls and rho keeps
that bound; the run ends after ``max_iterations``, when an accepted step lowers the true norm
by less than ``norm_tol``, or when :data:`NORM_MISSES` steps in a row do not lower it
(``hist.stopped`` says so). The history records per iterate the true norm and per step the
certified one (``norm_true``, ``norm_certified``). A checkpoint belongs to one objective (and
performance weight): another does not resume it.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walkbmi.bmi.conditioning import gain_deviation, relative_gains
from walkbmi.bmi.robust import NORMS, check_objective, performance_matrix, robust_step
from walkbmi.bmi.settings import BMI_DEFAULTS as D
from walkbmi.bmi.step import BMIError, bmi_step
from walkbmi.control.params import check_xi, xi0
from walkbmi.io import write_npz


@dataclass
class BMIHistory:
    """The record of a BMI run: every iterate, its spectral radius, and each step's certificate.

    Parameters
    ----------
    xi : list of ndarray
        The iterates xi^0, xi^1, ... (shape (275,) each).
    rho : list of float
        The true spectral radius rho(A(xi^l)) of every iterate.
    rho_predicted : list of float
        rho(Ahat^l) of every accepted step.
    gamma : list of float
        Each accepted step's gamma (robust objectives: ``1 - r^2`` of the Lyapunov condition's
        bound r, which the step certified for its first-order model).
    eta : list of float
        Each accepted step's ``|dxi|^2`` bound.
    seconds : list of float
        Time per accepted iteration.
    sensitivity_seconds : list of float
        Of which computing (A, A-bar).
    sdp_seconds : list of float
        Of which the SDPs.
    Ahat : list of ndarray
        The first-order models ``A + Abar dxi`` in section coordinates (for Theorem 1).
    W : list of ndarray
        The Lyapunov matrices, in the balanced coordinates of each step
        (:func:`walkbmi.bmi.balance`); for the robust objectives the norm's certificate P (in
        the step's balanced, scaled coordinates, :mod:`walkbmi.bmi.robust`).
    rejected : list of tuple
        ``(iteration, eta_max, rho_true)`` of every rejected step, with the screen's admissible
        success rate as a fourth entry when the screen refused it.
    eta_max : float
        The current trust region.
    orbit : str
        Fingerprint of the orbit the run belongs to (:func:`walkbmi.control.orbit_fingerprint`).
    admissible_rate : list of float
        The admissibility screen's success rate of every iterate (empty when the run had no
        screen; see :func:`run_bmi`).
    admissible_radius : list of float
        Per accepted step with admissibility rows, how far the design section errors could
        be scaled and keep every condition to first order (:mod:`walkbmi.bmi.step`).
    stopped : str
        Why the iteration ended before ``rho_target`` (the screen refused every step); empty
        otherwise.
    objective : str
        ``"rho"``, ``"hinf"`` or ``"h2"`` (:func:`run_bmi`).
    performance_weight : float or list of float
        The robust objectives' performance weight (:func:`walkbmi.bmi.robust.performance_matrix`).
    norm_true : list of float
        Robust objectives: the norm of the true linearization (A(xi^l), B(xi^l)) of every
        iterate.
    norm_certified : list of float
        Robust objectives: the norm each accepted step's LMIs certify for its first-order model.
    norm_predicted : list of float
        Robust objectives: the true norm of each accepted step's first-order model.

    Examples
    --------
    >>> from walkbmi.bmi import BMIHistory
    >>> from walkbmi.control import default_bmi_history_path
    >>> hist = BMIHistory.load(default_bmi_history_path())
    >>> [round(r, 4) for r in hist.rho], len(hist.Ahat), hist.Ahat[0].shape
    ([1.0005, 0.9463, 0.8809, 0.8509, 0.8158, 0.8023, 0.7789, 0.7549, 0.7323], 8, (21, 21))
    """
    xi: list = field(default_factory=list)  # xi^0, xi^1, ...
    rho: list = field(default_factory=list)  # rho(A(xi^l))
    rho_predicted: list = field(default_factory=list)  # rho(Ahat^l) of accepted steps
    gamma: list = field(default_factory=list)
    eta: list = field(default_factory=list)
    seconds: list = field(default_factory=list)
    sensitivity_seconds: list = field(default_factory=list)
    sdp_seconds: list = field(default_factory=list)
    Ahat: list = field(default_factory=list)
    W: list = field(default_factory=list)
    rejected: list = field(default_factory=list)  # (iteration, eta_max, rho_true)
    admissible_rate: list = field(default_factory=list)  # screen(xi) of every iterate
    admissible_radius: list = field(default_factory=list)  # r / r_design of accepted steps
    stopped: str = ""  # why the iteration ended before rho_target (empty: it did not)
    eta_max: float = D.eta_max
    orbit: str = ""  # fingerprint of the orbit the run belongs to (walkbmi.control.xifile)
    objective: str = "rho"
    performance_weight: object = D.performance_weight
    norm_true: list = field(default_factory=list)  # robust: |G| of A(xi^l), B(xi^l)
    norm_certified: list = field(default_factory=list)  # robust: each step's LMI bound
    norm_predicted: list = field(default_factory=list)  # robust: |G| of the first-order model

    def save(self, path: Path) -> None:
        """Write the history as a checkpoint (``.npz``, atomically).

        Parameters
        ----------
        path : Path
            The file (:func:`run_bmi` uses ``<checkpoint_dir>/bmi_checkpoint.npz``).

        Examples
        --------
        >>> import tempfile
        >>> from pathlib import Path
        >>> from walkbmi.bmi import BMIHistory
        >>> from walkbmi.control import default_bmi_history_path
        >>> hist = BMIHistory.load(default_bmi_history_path())
        >>> path = Path(tempfile.mkdtemp()) / "bmi_checkpoint.npz"
        >>> hist.save(path)
        >>> BMIHistory.load(path).rho == hist.rho
        True
        """
        n = np.shape(self.Ahat[0])[0] if self.Ahat else 21  # the section's 21, or a family's
        arrays = {"xi": np.array(self.xi), "Ahat": np.array(self.Ahat).reshape(-1, n, n),
                  "W": np.array(self.W).reshape(-1, n, n)}
        meta = {k: getattr(self, k) for k in ("rho", "rho_predicted", "gamma", "eta", "seconds",
                                              "sensitivity_seconds", "sdp_seconds", "rejected",
                                              "eta_max", "orbit", "admissible_rate",
                                              "admissible_radius", "stopped", "objective",
                                              "performance_weight", "norm_true",
                                              "norm_certified", "norm_predicted")}
        meta["performance_weight"] = np.asarray(self.performance_weight, dtype=float).tolist()
        write_npz(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: Path) -> "BMIHistory":
        """Read a history written by :meth:`save`.

        Parameters
        ----------
        path : Path
            The checkpoint (:func:`walkbmi.control.default_bmi_history_path` for the run
            that made the packaged xi*).

        Returns
        -------
        BMIHistory
            The history.

        Examples
        --------
        >>> from walkbmi.bmi import BMIHistory
        >>> from walkbmi.control import default_bmi_history_path, orbit_fingerprint
        >>> hist = BMIHistory.load(default_bmi_history_path())
        >>> len(hist.xi), hist.orbit == orbit_fingerprint(orbit)
        (9, True)
        """
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            h = cls(xi=list(z["xi"]), Ahat=list(z["Ahat"]), W=list(z["W"]))
        for k, v in meta.items():
            setattr(h, k, v)
        return h


def theorem1_check(Ahats, A_final) -> dict:
    """Is A(xi^N) in the convex hull of the Ahat^l (Theorem 1)?

    An LP in the weights alpha minimizes the entrywise 1-norm distance
    ``|sum alpha_l Ahat^l - A(xi^N)|_1``.

    Parameters
    ----------
    Ahats : list of ndarray
        The first-order models Ahat^l of the accepted steps (:attr:`BMIHistory.Ahat`).
    A_final : ndarray
        The true Jacobian at the last iterate.

    Returns
    -------
    dict
        ``in_hull`` (distance at most 1e-6 relative), ``distance``, ``relative_distance`` (to
        ``max(1, |A_final|_1)``) and the weights ``alpha``; with no Ahat, ``in_hull`` False and an
        infinite distance.

    Examples
    --------
    >>> from walkbmi.bmi import theorem1_check
    >>> A = np.array([[1.1, 0.2], [0.0, 0.5]])
    >>> check = theorem1_check([A, 0.5 * A], 0.75 * A)
    >>> check["in_hull"], np.round(check["alpha"], 3)
    (True, array([0.5, 0.5]))
    >>> theorem1_check([A], 0.5 * A)["in_hull"]
    False
    >>> theorem1_check([], A)["relative_distance"]       # no accepted step: nothing to check
    inf
    """
    from scipy.optimize import linprog

    if not Ahats:
        return {"in_hull": False, "distance": float("inf"), "relative_distance": float("inf"),
                "alpha": []}
    V = np.array([a.ravel() for a in Ahats]).T  # 441 x N
    n, N = V.shape
    # variables: alpha (N), slack s (n); |V alpha - a| <= s
    c = np.concatenate([np.zeros(N), np.ones(n)])
    a = A_final.ravel()
    A_ub = np.block([[V, -np.eye(n)], [-V, -np.eye(n)]])
    b_ub = np.concatenate([a, -a])
    A_eq = np.concatenate([np.ones(N), np.zeros(n)])[None, :]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0],
                  bounds=[(0, None)] * (N + n), method="highs")
    dist = float(res.fun) if res.success else float("inf")
    scale = max(1.0, float(np.abs(a).sum()))
    return {"in_hull": bool(res.success and dist <= 1e-6 * scale), "distance": dist,
            "relative_distance": dist / scale,
            "alpha": res.x[:N].tolist() if res.success else []}


def run_bmi(sensitivity, xi_start=None, rho_target: float = D.rho_target,
            max_iterations: int = D.max_iterations, w: float = D.w, eta_max: float = D.eta_max,
            eta_cap: float = D.eta_cap, kappa: float | None = D.kappa, mu: float = D.mu,
            checkpoint_dir=None, progress=None, fingerprint: str = "",
            screen=None, contact=None, design_errors=None, objective: str = D.objective,
            performance_weight=D.performance_weight, norm_tol: float = D.norm_tol) -> BMIHistory:
    """Iterate BMI steps from ``xi_start`` (xi0) until rho(A) <= rho_target (or, for a robust
    objective, until the norm stops falling).

    The defaults are :data:`walkbmi.bmi.settings.BMI_DEFAULTS`. The conditioning cones
    (``kappa``) and the gain penalty (``mu > 0``) need an orbit's Gauss nodes
    (``sensitivity.pj.nodes``); pass ``kappa=None, mu=0.0`` for an abstract family.

    Parameters
    ----------
    sensitivity : walkbmi.poincare.sensitivity.Sensitivity
        ``sensitivity.compute(xi) -> (A, Abar)`` and ``sensitivity.pj.jacobian(xi) -> A``
        (any object with these, e.g. an abstract linear family); the robust objectives use
        ``sensitivity.compute_disturbance(xi) -> (A, Abar, B, Bbar)`` and
        ``sensitivity.pj.jacobians(xi) -> (A, B)`` instead.
    xi_start : ndarray, shape (275,), optional
        The first iterate (default xi0).
    rho_target : float
        Stop when the true spectral radius is at most this. Robust objectives: the bound of
        the Lyapunov condition (rho may not exceed it, or, above it, grow).
    max_iterations : int
        Most accepted iterations.
    w : float
        Weight of -gamma against eta in the cost (19) (robust: of the relative norm
        decrease).
    eta_max : float
        Initial trust region ``|dxi|^2 <= eta_max``.
    eta_cap : float
        Largest trust region.
    kappa : float or None
        Bound of the conditioning cones; None drops them.
    mu : float
        Weight of the gain penalty; 0 drops it.
    checkpoint_dir : str or Path, optional
        Where ``bmi_checkpoint.npz`` is written after each accepted iteration and resumed from.
    progress : callable, optional
        Receives a line per iteration.
    fingerprint : str
        The orbit's fingerprint, recorded in the checkpoint: a checkpoint of another orbit is
        not resumed.
    screen : callable, optional
        ``screen(xi) -> float``, the admissible success rate of the walks under ``xi`` (e.g.
        :class:`walkbmi.robustness.AdmissibilityScreen`). A step is accepted only if it lowers
        rho (or the robust norm; or widens the first-order admissible scale, below) **and**
        does not lower this rate below the current iterate's; otherwise it is rejected and
        the trust region halved, as for rho. When the screen has refused
        :data:`SCREEN_REFUSALS` steps in a row (the trust region shrunk eightfold), the
        iteration stops there (``hist.stopped`` says so): the objective and the admissible
        success are in conflict at this iterate.
    contact : walkbmi.poincare.ContactLinearization, optional
        The first-order admissibility rows along a step; with ``design_errors`` each step keeps
        them within their margins over the ellipsoid it certifies
        (:class:`walkbmi.bmi.step.AdmissibilityTerms`). Rows the unilateral model does not
        impose (the flat toe-strike impulse's CoP: such a landing goes heel and toe first,
        :mod:`walkbmi.hybrid.landing`) and rows without margin on the orbit are left out. A
        step that widens the certified radius by 2 % may raise rho by up to
        :data:`ADMISSIBILITY_RHO_SLACK`. Objective ``"rho"`` only.
    design_errors : callable, optional
        ``design_errors(xi) -> Z`` (21, k): section errors the certified ellipsoid should
        contain (e.g. :meth:`walkbmi.robustness.AdmissibilityScreen.section_errors`).
    objective : {"rho", "hinf", "h2"}
        What the steps lower (module doc; :mod:`walkbmi.bmi.robust`).
    performance_weight : float or array_like, shape (21,)
        The robust objectives' performance output ``y = diag(c) z``
        (:func:`walkbmi.bmi.robust.performance_matrix`); > 0.
    norm_tol : float
        A robust run stops when an accepted step lowers the true norm by less than this
        fraction.

    Returns
    -------
    BMIHistory
        Every iterate, rho, the predicted rho, the Ahat^l and W^l, and the rejected steps;
        for a robust objective also the true and certified norms.

    Raises
    ------
    BMIError
        If a BMI step's SDP fails even at the smallest trust region.
    TypeError
        If ``kappa`` or ``mu`` asks for orbit data that ``sensitivity.pj`` does not have.
    ValueError
        For an unknown objective, a non-positive performance weight, admissibility rows with a
        robust objective, a robust objective from an unstable start, or a checkpoint in
        ``checkpoint_dir`` made for another objective or weight.

    Examples
    --------
    A family whose first-order model is exact; one parameter moves the eigenvalue 1.2:

    >>> from types import SimpleNamespace
    >>> from walkbmi.bmi import run_bmi
    >>> from walkbmi.control import xi0
    >>> A0, Abar = np.diag([1.2, 0.5]), np.zeros((2, 2, 275))
    >>> Abar[0, 0, 0] = -1.0
    >>> jacobian = lambda xi: A0 + Abar @ (xi - xi0())
    >>> family = SimpleNamespace(jacobian=jacobian, compute=lambda xi: (jacobian(xi), Abar))
    >>> family.pj = family
    >>> hist = run_bmi(family, kappa=None, mu=0.0)
    >>> [round(r, 3) for r in hist.rho], hist.rejected
    ([1.2, 0.5], [])

    The H-infinity objective on a stable family with a ground-height input: the pole at 0.9
    moves in, the norm falls (true and certified), rho stays below its bound:

    >>> A0 = np.diag([0.9, 0.5])
    >>> B, Bbar = np.ones((2, 1)), np.zeros((2, 1, 275))
    >>> jacobians = lambda xi: (jacobian(xi), B)
    >>> robust = SimpleNamespace(jacobians=jacobians,
    ...                          compute_disturbance=lambda xi: (jacobian(xi), Abar, B, Bbar))
    >>> robust.pj = robust
    >>> hist = run_bmi(robust, objective="hinf", max_iterations=2, eta_max=0.04, kappa=None,
    ...                mu=0.0, rho_target=0.8)
    >>> [round(g, 2) for g in hist.norm_true], [round(r, 2) for r in hist.rho]
    ([10.2, 3.89, 2.64], [0.9, 0.7, 0.5])
    >>> all(c >= t for c, t in zip(hist.norm_certified, hist.norm_predicted))
    True

    On the packaged orbit (``walkbmi bmi``; about two minutes):

    >>> from walkbmi.poincare.sensitivity import Sensitivity
    >>> hist = run_bmi(Sensitivity(pj))                                   # doctest: +SKIP
    >>> round(hist.rho[-1], 4)                                             # doctest: +SKIP
    0.7323
    """
    objective = check_objective(objective)
    robust = objective != "rho"
    if robust:  # checked up front; C takes the section's dimension once A is known
        performance_matrix(performance_weight, max(np.size(performance_weight), 1)
                           if np.ndim(performance_weight) else 1)
    weight = np.asarray(performance_weight, dtype=float).tolist()
    if robust and contact is not None:
        raise ValueError(f"the admissibility rows (contact) work with objective 'rho' only, "
                         f"not {objective!r}")
    pj = sensitivity.pj
    path = Path(checkpoint_dir) / "bmi_checkpoint.npz" if checkpoint_dir else None
    hist = None
    if path is not None and path.exists():
        hist = BMIHistory.load(path)
        if hist.orbit != fingerprint:  # a run on another orbit: its iterates mean nothing here
            if progress:
                progress(f"{path} belongs to another orbit ({hist.orbit or '?'}); starting over")
            hist = None
        else:
            _check_same_design(path, hist, objective, weight, robust)
            if progress:
                progress(f"resuming from {path}: {len(hist.xi) - 1} iterations done")
    if hist is None:
        xi = check_xi(xi0() if xi_start is None else xi_start)
        hist = BMIHistory(xi=[xi], eta_max=eta_max, orbit=fingerprint, objective=objective,
                          performance_weight=weight if robust else D.performance_weight)
        if robust:
            A, B = pj.jacobians(xi)
            hist.norm_true = [NORMS[objective](A, B, performance_matrix(weight, A.shape[0]))]
        else:
            A = pj.jacobian(xi)
        hist.rho = [float(np.abs(np.linalg.eigvals(A)).max())]
    if robust and not np.isfinite(hist.norm_true[-1]):
        raise ValueError(f"the {objective} norm needs a stable start (rho(A) = "
                         f"{hist.rho[-1]:.4f} >= 1): lower rho first (objective 'rho') and "
                         f"start from that design (xi_start, walkbmi bmi --xi)")
    if screen is not None and len(hist.admissible_rate) < len(hist.xi):
        hist.admissible_rate = [float(screen(np.asarray(x))) for x in hist.xi]
        if progress:
            progress(f"admissible success of the start: {hist.admissible_rate[-1]:.3f}")
    it = len(hist.xi) - 1

    def more_to_do():
        if it >= max_iterations:
            return False
        if not robust:
            return hist.rho[-1] > rho_target
        g = hist.norm_true
        return len(g) < 2 or g[-2] - g[-1] >= norm_tol * g[-2]

    while more_to_do():
        t0 = time.perf_counter()
        xi = np.asarray(hist.xi[-1])
        if robust:
            A, Abar, B, Bbar = sensitivity.compute_disturbance(xi)
        else:
            A, Abar = sensitivity.compute(xi)
        t_sens = time.perf_counter() - t0
        if (kappa or mu > 0) and not hasattr(pj, "nodes"):
            raise TypeError("the conditioning cones (kappa) and the gain penalty (mu) need the "
                            "orbit's Gauss nodes (sensitivity.pj.nodes); for an abstract family "
                            "pass kappa=None, mu=0.0")
        decoupling = relative_gains(pj, xi, every=D.decoupling_every) if kappa else None
        gains = gain_deviation(pj, xi, hist.xi[0]) if mu > 0 else None
        terms = admissibility_terms(contact, xi, design_errors) if contact is not None else None
        sdp = 0.0
        refusals = misses = 0
        while True:
            try:
                if robust:
                    step = robust_step(A, Abar, B, Bbar, objective, performance_weight,
                                       rho_bound=rho_target, w=w, eta_max=hist.eta_max,
                                       decoupling=decoupling, kappa=kappa, gains=gains, mu=mu)
                else:
                    step = bmi_step(A, Abar, w=w, eta_max=hist.eta_max, decoupling=decoupling,
                                    kappa=kappa, gains=gains, mu=mu, contact=terms)
                sdp += step.sdp_seconds
            except BMIError:
                if hist.eta_max < 1e-6:
                    raise
                hist.eta_max /= 2
                continue
            xi_new = xi + step.dxi
            if robust:
                A_new, B_new = pj.jacobians(xi_new)
                norm_new = NORMS[objective](A_new, B_new,
                                            performance_matrix(weight, A_new.shape[0]))
                rho_new = float(np.abs(np.linalg.eigvals(A_new)).max())
                why = f"{objective} {norm_new:.4g}, rho {rho_new:.4f}"
                better = (norm_new < hist.norm_true[-1]
                          and rho_new <= max(rho_target, hist.rho[-1]))
            else:
                rho_new = float(np.abs(np.linalg.eigvals(pj.jacobian(xi_new))).max())
                why = f"rho {rho_new:.4f}"
                better = rho_new < hist.rho[-1] or _more_admissible(step, rho_new, hist.rho[-1])
            screened = False
            if better:
                if screen is None:
                    break
                rate_new = float(screen(xi_new))
                if rate_new >= hist.admissible_rate[-1]:
                    break
                screened = True
                why = (f"admissible success {rate_new:.3f} < {hist.admissible_rate[-1]:.3f} "
                       f"({why})")
            hist.rejected.append((it, hist.eta_max, rho_new) if not screened
                                 else (it, hist.eta_max, rho_new, rate_new))
            # halve the step actually taken (eta_max may not have been the active bound)
            shrunk = min(hist.eta_max, step.eta) / 2
            if progress:
                progress(f"iteration {it + 1}: step rejected ({why}), trust region "
                         f"eta_max {hist.eta_max:.3g} -> {shrunk:.3g}")
            hist.eta_max = shrunk
            refusals = refusals + 1 if screened else 0
            misses = misses + 1 if robust and not screened else 0
            if refusals >= SCREEN_REFUSALS:
                break  # the steps that lower the objective cost admissible walks: stop here
            if misses >= NORM_MISSES:
                break  # a robust run's local optimum at this iterate
            if hist.eta_max < 1e-6:
                raise BMIError(f"no step within the trust region lowers the "
                               f"{'spectral radius' if not robust else objective + ' norm'}")
        if refusals >= SCREEN_REFUSALS or misses >= NORM_MISSES:
            lowering = (f"lowering rho below {hist.rho[-1]:.4f}" if not robust else
                        f"lowering the {objective} norm below {hist.norm_true[-1]:.4g}")
            if refusals >= SCREEN_REFUSALS:
                hist.stopped = (f"the screen refused {refusals} steps in a row (trust region "
                                f"down to |dxi|^2 <= {hist.eta_max:.3g}): {lowering} cost "
                                f"admissible walks")
            else:
                hist.stopped = (f"{misses} steps in a row did not lower the {objective} norm of "
                                f"the true linearization with rho within its bound (trust "
                                f"region down to |dxi|^2 <= {hist.eta_max:.3g}): the "
                                f"alternation's local optimum at this iterate")
            if progress:
                progress(f"stopped: {hist.stopped}")
            if path is not None:  # the refusals and the reason belong to the record
                hist.save(path)
            break
        if robust:
            predicted_gain = hist.norm_true[-1] - step.norm_predicted
            gain = hist.norm_true[-1] - norm_new
        else:
            predicted_gain = hist.rho[-1] - step.rho_predicted
            gain = hist.rho[-1] - rho_new
        if predicted_gain > 0 and gain >= 0.5 * predicted_gain:
            hist.eta_max = min(2 * hist.eta_max, eta_cap)
        it += 1
        hist.xi.append(xi_new)
        hist.rho.append(rho_new)
        if screen is not None:
            hist.admissible_rate.append(rate_new)
        hist.rho_predicted.append(step.rho_predicted)
        if getattr(step, "admissible_radius", None) is not None:
            hist.admissible_radius.append(step.admissible_radius)
        if robust:  # the Lyapunov condition certified rho(Ahat)^2 <= 1 - gamma, r = rho bound
            hist.gamma.append(1.0 - step.rho_bound ** 2)
            hist.W.append(step.P)
            hist.norm_true.append(norm_new)
            hist.norm_certified.append(step.bound)
            hist.norm_predicted.append(step.norm_predicted)
        else:
            hist.gamma.append(step.gamma)
            hist.W.append(step.W)
        hist.eta.append(step.eta)
        hist.Ahat.append(A + Abar @ step.dxi)
        hist.sensitivity_seconds.append(t_sens)
        hist.sdp_seconds.append(sdp)
        hist.seconds.append(time.perf_counter() - t0)
        if path is not None:
            hist.save(path)
        if progress:
            extra = ""
            if getattr(step, "admissible_radius", None) is not None:
                extra += (f", first-order admissible up to {step.admissible_radius_start:.3g}"
                          f" -> {step.admissible_radius:.3g} x the design errors")
            if screen is not None:
                extra += f", admissible success {hist.admissible_rate[-1]:.3f}"
            if robust:
                progress(f"iteration {it}: {objective} {hist.norm_true[-2]:.4g} -> "
                         f"{norm_new:.4g} (certified {step.bound:.4g}, predicted "
                         f"{step.norm_predicted:.4g}), rho {hist.rho[-2]:.4f} -> {rho_new:.4f}"
                         f" (bound {step.rho_bound:.4f}), |dxi|^2 {step.eta:.3g}, "
                         f"{hist.seconds[-1]:.1f} s{extra}")
            else:
                progress(f"iteration {it}: rho {hist.rho[-2]:.4f} -> {rho_new:.4f} (predicted "
                         f"{step.rho_predicted:.4f}), gamma {step.gamma:.4f}, |dxi|^2 "
                         f"{step.eta:.3g}, {hist.seconds[-1]:.1f} s{extra}")
    return hist


def _check_same_design(path, hist, objective, weight, robust) -> None:
    """Refuse to resume a checkpoint made for another objective or performance weight."""
    if hist.objective != objective:
        raise ValueError(f"{path} is a checkpoint of the {hist.objective!r} objective; it cannot "
                         f"be resumed with objective {objective!r} (use another output folder "
                         f"or remove it)")
    if robust and not np.allclose(np.asarray(hist.performance_weight, dtype=float),
                                  np.asarray(weight, dtype=float), rtol=1e-12, atol=0):
        raise ValueError(f"{path} is a checkpoint of the {objective!r} objective with performance "
                         f"weight {hist.performance_weight}; it cannot be resumed with weight "
                         f"{weight} (use another output folder or remove it)")


def admissibility_terms(contact, xi, design_errors):
    """The :class:`walkbmi.bmi.step.AdmissibilityTerms` of ``contact`` at ``xi`` (see
    :func:`run_bmi` for the rows left out).

    Parameters
    ----------
    contact : walkbmi.poincare.ContactLinearization
    xi : ndarray, shape (275,)
    design_errors : callable
        ``design_errors(xi) -> Z`` (21, k).

    Returns
    -------
    walkbmi.bmi.step.AdmissibilityTerms
    """
    from walkbmi.bmi.step import AdmissibilityTerms

    rows = contact.rows(xi)
    G, Gbar = contact.rows_jacobian(xi)
    keep = [j for j in range(len(rows.value))
            if rows.value[j] > 0 and not (rows.where[j] == "toe strike"
                                          and rows.name[j].startswith("cop"))]
    if design_errors is None:
        raise TypeError("contact rows need design_errors (the section errors to certify)")
    Z = np.asarray(design_errors(xi), dtype=float)
    return AdmissibilityTerms(rows.value[keep], G[keep], Gbar[keep], Z,
                              labels=[rows.label(j) for j in keep])


def _more_admissible(step, rho_new, rho) -> bool:
    """A step with admissibility rows that widens the first-order admissible scale by 2 % or more
    may cost rho up to 0.01 (the first-order model keeps it; the truth may differ), if the
    walk stays stable."""
    r, r0 = step.admissible_radius, step.admissible_radius_start
    return (r is not None and r0 is not None and r >= 1.02 * r0
            and rho_new <= min(rho + ADMISSIBILITY_RHO_SLACK, 0.999))


#: consecutive steps refused by the screen (each halving the trust region) that end the run
SCREEN_REFUSALS = 3

#: consecutive steps of a robust objective that do not lower the true norm (each halving the
#: trust region) that end the run: a local optimum of the alternation
NORM_MISSES = 4

#: how much rho a step that widens the certified admissible radius may cost
ADMISSIBILITY_RHO_SLACK = 0.01
