"""First-order admissibility along one closed-loop step, as linear functions of the section error.

For a section error ``z`` (the 21 coordinates of :mod:`walkbmi.poincare.section`; the state
``x* + T z`` just before toe strike) every admissibility condition ``g >= 0`` of the one rule
(:func:`walkbmi.hybrid.admissibility.conditions`) changes, to first order, by
``gradient(xi) @ z`` along the closed-loop step under the controller parameters ``xi``:

    g(z) ~ value + gradient(xi) @ z,        d gradient / d xi = Gbar (m x 21 x 275).

**Where.** At the toe strike (its impulse on the foot, and the heights of the landing toes), at
every grid point of the Gauss-Legendre scheme of :class:`PoincareJacobian` in each phase (the
ends of its Gauss steps, phase start included) but the breakpoints of the desired evolution
(``len(pj.steps[i]) + 1`` minus the interior breakpoints), at the swing-heel strike (its
impulse on the heel and the released toes' separation velocities) and at mid swing (the swing
foot's three points at the grid point nearest the middle of the flat-foot phase, where the
gait NLP asks for clearance). Interior instants are at a fixed time since the phase began;
the last instant of a phase is its guard crossing (the deviation there is the
saltation-projected one, so it compares with the perturbed crossing state, whatever its time),
and so are the impulses' pre-impact states. The breakpoints are left out because the feedback
gain ``Gamma_x`` jumps there (each piece of ``q_d(theta)`` is its own fit, and the
pieces' third derivatives differ), so a condition that depends on the input has a kink in
``z`` at that instant: its one-sided gradients differ (by up to 6 % on the packaged orbit), and
the neighbouring grid points, a Gauss step away, cover it.

**What.** The state deviation is ``Phi_i(t, 0)`` from the phase's entry deviation (the
products of :class:`PoincareJacobian`'s Gauss steps and impact Jacobians); the input's is
``Gamma_x(xi) dx`` (:func:`closed_loop_factors`); the contact force's is
``Lam_x dx + Lam_u du`` (:meth:`Linearization.open_loop_forces`); the stance-foot points'
(which carry the CoP edges) from their Jacobians; an impulse's by AD of the impact's one
expression (:func:`walkbmi.hybrid.impacts.impact_sx`). Each condition is in physical units and
measured against :class:`walkbmi.hybrid.admissibility.Limits`:

* ``normal`` (N or N s): ``F_z - limit``;
* ``friction`` (N or N s): ``r F_z - |F_xy|``, the linear form of the rule's
  ``(r F_z)^2 - |F_xy|^2`` (the same sign for ``F_z >= 0``; its gradient is defined while the
  tangential force is not zero);
* ``cop <edge>`` (m): the CoP's distance inside the edge minus the margin, the rule's
  ``F_z d_k - m F_z`` divided by ``F_z`` (its value is the rule's divided by the nominal
  ``F_z``; its gradient is that of the distance itself, which is what
  :func:`walkbmi.hybrid.admissibility.check_segment` reports; the two gradients agree where
  the condition binds);
* ``separation <point>`` (m/s), ``landing height <point> above|below`` (m, the landing toe's
  height within the sole's ``ground_tolerance_m``), ``clearance <point>`` (m, swing point
  height above ``clearance_m``).

The nominal states and contact forces of an invariant orbit do not depend on xi (Assumption
3), so ``value`` does not either; ``gradient`` does through ``Gamma_x``. ``Gbar`` is the exact
derivative of the discretized ``gradient`` (forward mode through the same Gauss steps, with the
rank-1 factors of ``d Gamma_x / d xi`` of :func:`closed_loop_factors`, as
:mod:`walkbmi.poincare.sensitivity` does for A-bar): each parameter moves the rows of its own
phase and, through the entry deviations, the rows after it in the step (2, 3, heel strike, 1).

**In a design.** Over an ellipsoid of section errors ``{z = L w : |w| <= 1}`` a row holds to
first order iff ``|L^T gradient_j| <= value_j``; with ``gradient_j + Gbar_j dxi`` it is a
second-order cone in ``dxi`` for a fixed ``L``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from walkbmi.control.params import N_XI, check_xi, phase_slices, unpack
from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import SUPPORT as PHASE_SUPPORT
from walkbmi.hybrid.admissibility import Limits, conditions, wrench_terms
from walkbmi.hybrid.impacts import impact_sx
from walkbmi.hybrid.impulses import RELEASED
from walkbmi.poincare import section
from walkbmi.poincare.sensitivity import Sensitivity, _expand
from walkbmi.poincare.variational import closed_loop_factors, stack_pieces

N_X = 2 * N_Q
STEP_ORDER = (2, 3, 1)  # phases after the toe strike at x*, in order
FOOT_KEYS = ("h", "rt", "lt")
#: edge names of each support, in the order of :func:`wrench_terms`' distances
EDGES = {"point": (), "foot": ("h-rt", "rt-lt", "lt-h"), "toe line": ("rt end", "lt end")}
SWING_POINTS = ("sw_h", "sw_rt", "sw_lt")
LANDING_TOES = ("st_rt", "st_lt")  # the toe strike's support points off the pinned heel


@dataclass
class ContactRows:
    """Admissibility conditions ``g >= 0`` along one step, to first order in the section error.

    ``g(z) ~ value + gradient @ z`` for a section error ``z`` (21 coordinates of
    :mod:`walkbmi.poincare.section`) under the ``xi`` the rows were made for.

    Parameters
    ----------
    value : numpy.ndarray (m,)
        Nominal slack of each condition against its limit (``unit``), on the orbit.
    gradient : numpy.ndarray (m, 21)
        ``d g / d z``.
    where : list of str
        ``"toe strike"``, ``"phase 2"``, ``"phase 3"``, ``"swing-heel strike"``, ``"phase 1"``
        or ``"mid swing"``.
    phase : numpy.ndarray (m,) of int
        The phase the instant belongs to (an impact: the phase it ends, 1 or 3).
    time : numpy.ndarray (m,)
        Time since the step began at the toe strike (s).
    phase_time : numpy.ndarray (m,)
        Time since the phase began (s; an impact: the duration of the phase it ends).
    name : list of str
        ``"normal"``, ``"friction"``, ``"cop <edge>"``, ``"separation <point>"``,
        ``"landing height <point> above"`` / ``"... below"``, ``"clearance <point>"``.
    unit : list of str
        ``"N"``, ``"N s"``, ``"m"`` or ``"m/s"``.

    Examples
    --------
    >>> from walkbmi.control.params import xi0
    >>> from walkbmi.poincare import ContactLinearization
    >>> rows = ContactLinearization(pj).rows(xi0())
    >>> rows.gradient.shape[1], sorted(set(rows.unit))
    (21, ['N', 'N s', 'm', 'm/s'])
    >>> print(rows.label(0))
    toe strike t=0.0000 s: normal (N s)
    """

    value: np.ndarray
    gradient: np.ndarray
    where: list
    phase: np.ndarray
    time: np.ndarray
    phase_time: np.ndarray
    name: list
    unit: list

    def __len__(self) -> int:
        return len(self.value)

    def label(self, j: int) -> str:
        """A readable label of row ``j``: where, when and what.

        Parameters
        ----------
        j : int
            Row index.

        Returns
        -------
        str

        Examples
        --------
        >>> from walkbmi.control.params import xi0
        >>> from walkbmi.poincare import ContactLinearization
        >>> contact = ContactLinearization(pj)
        >>> rows, contact_time = contact.rows(xi0()), contact.duration[2]
        >>> j = rows.name.index("friction", rows.where.index("phase 3"))
        >>> label = rows.label(j)          # phase 3 begins when the flat-foot phase ends
        >>> label == f"phase 3 t={contact_time:.4f} s: friction (N)"
        True
        """
        return f"{self.where[j]} t={self.time[j]:.4f} s: {self.name[j]} ({self.unit[j]})"

    def select(self, where: str) -> np.ndarray:
        """Indices of the rows at ``where``.

        Parameters
        ----------
        where : str
            One of the values of :attr:`where`.

        Returns
        -------
        numpy.ndarray of int

        Examples
        --------
        >>> from walkbmi.control.params import xi0
        >>> from walkbmi.poincare import ContactLinearization
        >>> rows = ContactLinearization(pj).rows(xi0())
        >>> [rows.name[j] for j in rows.select("swing-heel strike")]
        ['normal', 'friction', 'separation st_rt', 'separation st_lt']
        """
        return np.array([j for j, w in enumerate(self.where) if w == where], dtype=int)


def _wrench_condition_function(support, k, normal, ratio, margin):
    """CasADi ``(lam, pts) -> (g, dg/dlam, dg/dpts)`` of the rule's conditions in physical form:
    normal (lam's unit), friction ``r F_z - |F_xy|`` and each CoP distance minus the margin (m);
    ``pts`` the stance foot's (x, y) of heel, right toe, left toe."""
    lam, p = ca.SX.sym("lam", k), ca.SX.sym("pts", 6)
    pts = {key: (p[2 * n], p[2 * n + 1]) for n, key in enumerate(FOOT_KEYS)}
    fz, (fx, fy), _ = wrench_terms(support, lam, pts)
    out, names = [], []
    edges = iter(EDGES[support])
    for name, g in conditions(support, lam, pts, normal, ratio, margin):
        if name == "friction":  # (r F_z)^2 - |F_t|^2 = (r F_z - |F_t|) (r F_z + |F_t|)
            g = g / (ratio * fz + ca.sqrt(fx ** 2 + fy ** 2))
        elif name == "cop":
            g, name = g / fz, f"cop {next(edges)}"
        out.append(g)
        names.append(name)
    g = ca.vertcat(*out)
    fn = ca.Function("wrench_conditions", [lam, p], [g, ca.jacobian(g, lam), ca.jacobian(g, p)])
    return fn, names


def _stance_xy(model, q):
    """The stance foot's (x, y) points (6,) and their Jacobian (6 x 14)."""
    xy = np.concatenate([model.point(f"st_{k}", q)[:2] for k in FOOT_KEYS])
    J = np.vstack([model.point_jacobian(f"st_{k}", q)[:2] for k in FOOT_KEYS])
    return xy, J


def _impact_function(model, impact, limits):
    """CasADi ``x- -> (g, dg/dx-)`` of one impact's conditions: the impulse's on its support and
    the released points' separation (names, units alongside)."""
    x = ca.vertcat(model.q_sx, model.qd_sx)
    qd_plus, lam, _ = impact_sx(model.sx("D"), impact.contact_jacobian, model.qd_sx)
    support = "foot" if impact.source == 1 else "point"
    fn, names = _wrench_condition_function(support, lam.shape[0], limits.normal_impulse_Ns,
                                           limits.impulse_friction_ratio,
                                           limits.impulse_cop_margin_m)
    pts = ca.vertcat(*[model.sx(f"p_st_{k}")[:2] for k in FOOT_KEYS])
    g = [fn(lam, pts)[0]]
    units = ["N s" if n in ("normal", "friction") else "m" for n in names]
    for point in RELEASED[impact.source]:
        g.append(model.sx(f"J_{point}")[2, :] @ qd_plus - limits.separation_mps)
        names.append(f"separation {point}")
        units.append("m/s")
    g = ca.vertcat(*g)
    return ca.Function(f"impact_conditions{impact.source}", [x], [g, ca.jacobian(g, x)]), \
        names, units


@dataclass
class _Phase:
    """The xi-independent data of one phase's sample instants (N + 1 of them)."""

    times: np.ndarray  # (N + 1,) phase times of the grid points
    keep: np.ndarray  # (N + 1,) bool: the grid points that are sample instants (not breaks)
    names: list  # condition names (r)
    value: np.ndarray  # (N + 1, r)
    g_x: np.ndarray  # (N + 1, r, 28): d g / dx at fixed u (forces and stance points)
    g_u: np.ndarray  # (N + 1, r, 8): d g / du
    pieces: dict  # the samples' stacked Linearization pieces (for Gamma_x(xi))


class ContactLinearization:
    """The admissibility conditions of one closed-loop step, linear in the section error.

    Parameters
    ----------
    pj : PoincareJacobian
        The variational scheme (Gauss-Legendre, the default) of the orbit; its grid, node
        pieces, impact Jacobians and saltation projections are reused.
    limits : walkbmi.hybrid.admissibility.Limits, optional
        The limits each condition is measured against; the ground's own,
        ``Limits.physical(hybrid.mu)``, by default.
    clearance_m : float
        Least height (m) of the swing foot's points at mid swing.

    Raises
    ------
    ValueError
        For a ``pj`` not of the Gauss-Legendre method (as :class:`Sensitivity`).

    Examples
    --------
    About 0.3 s to set up (one KKT solve and the closed-loop pieces per instant); then
    ``rows(xi)`` takes about 25 ms and ``rows_jacobian(xi)`` about 0.15 s:

    >>> from walkbmi.control.params import xi0
    >>> from walkbmi.poincare import ContactLinearization
    >>> contact = ContactLinearization(pj)
    >>> rows = contact.rows(xi0())
    >>> len(rows) == rows.gradient.shape[0], rows.where[0], rows.where[-1]
    (True, 'toe strike', 'mid swing')
    >>> G, Gbar = contact.rows_jacobian(xi0())
    >>> Gbar.shape[1:], bool(np.allclose(G, rows.gradient))
    ((21, 275), True)
    """

    def __init__(self, pj, limits: Limits | None = None, clearance_m: float = 0.0):
        t0 = time.perf_counter()
        self.sens = Sensitivity(pj)  # raises for the adaptive method
        self.pj = pj
        cl = pj.cl
        self.model, self.hybrid = cl.model, cl.hybrid
        self.limits = limits if limits is not None else Limits.physical(self.hybrid.mu)
        self.clearance_m = float(clearance_m)
        rec, model = pj.record, self.model
        self.duration = {i: float(rec["duration"][i]) for i in (1, 2, 3)}
        self.phases = {}
        for i in STEP_ORDER:
            self.phases[i] = self._phase_samples(i)
        # the impacts: toe strike at x*, heel strike at the end of phase 3
        self.impacts = {}
        for i, x in ((1, pj.x_star), (3, rec["x_minus"][3])):
            fn, names, units = _cached_impact_function(model, self.hybrid.impacts[i],
                                                       self.limits)
            g, dg = (np.asarray(v) for v in fn(x))
            self.impacts[i] = (g.ravel(), dg, names, units)
        tol = self.limits.ground_tolerance_m
        q = pj.x_star[:N_Q]
        self.landing = []  # (name, value, d/dx) of the landing toes' heights within tol
        for p in LANDING_TOES:
            z, Jz = model.point(p, q)[2], np.concatenate([model.point_jacobian(p, q)[2],
                                                          np.zeros(N_Q)])
            self.landing += [(f"landing height {p} above", z + tol, Jz),
                             (f"landing height {p} below", tol - z, -Jz)]
        ph2 = self.phases[2]
        self.mid = int(np.argmin(np.abs(ph2.times - 0.5 * self.duration[2])))
        x_mid = rec["sol"][2].sol(ph2.times[self.mid])
        self.clearance = [(f"clearance {p}", model.point(p, x_mid[:N_Q])[2] - self.clearance_m,
                           np.concatenate([model.point_jacobian(p, x_mid[:N_Q])[2],
                                           np.zeros(N_Q)])) for p in SWING_POINTS]
        self._labels = self._make_labels()
        self.setup_seconds = time.perf_counter() - t0
        self.seconds = None  # of the last rows() / rows_jacobian() call

    def _phase_samples(self, i) -> _Phase:
        pj, model, lin = self.pj, self.model, self.pj.lin
        rec = pj.record
        times = np.concatenate([[0.0], np.cumsum(pj.steps[i])])
        # at a breakpoint of the desired evolution Gamma_x jumps (the pieces' fits differ in
        # their third theta-derivative), so a condition there has a kink in z: no sample
        breaks = pj._break_times(i)[1:-1]
        keep = np.array([not np.any(np.isclose(t, breaks, rtol=0, atol=1e-12)) for t in times])
        states = [rec["sol"][i].sol(t) for t in times[:-1]] + [rec["x_minus"][i]]
        support = PHASE_SUPPORT[i]
        k = self.hybrid.domains[i].n_constraints
        lim = self.limits
        fn, names = _cached_wrench_function(support, k, lim.normal_force_N, lim.friction_ratio,
                                            lim.cop_margin_m)
        values, g_x, g_u, pieces = [], [], [], []
        for x in states:
            p = lin.pieces(i, x)
            pieces.append(p)
            u = self.pj.cl.control(i, x, lin._xi0)
            Lam_x, Lam_u, lam = lin.open_loop_forces(i, x, u)
            xy, Jxy = _stance_xy(model, x[:N_Q])
            g, dg_lam, dg_pts = (np.asarray(v) for v in fn(lam, xy))
            gx = dg_lam @ Lam_x
            gx[:, :N_Q] += dg_pts @ Jxy
            values.append(g.ravel())
            g_x.append(gx)
            g_u.append(dg_lam @ Lam_u)
        return _Phase(times, keep, names, np.array(values), np.array(g_x), np.array(g_u),
                      stack_pieces(pieces))

    def _make_labels(self):
        """(where, phase, step time, phase time, name, unit) of every row, in row order."""
        T2, T3 = self.duration[2], self.duration[3]
        start = {2: 0.0, 3: T2, 1: T2 + T3}
        out = []
        _, _, names, units = self.impacts[1]
        out += [("toe strike", 1, 0.0, self.duration[1], n, u) for n, u in zip(names, units)]
        out += [("toe strike", 1, 0.0, self.duration[1], n, "m") for n, _, _ in self.landing]
        for i in STEP_ORDER:
            ph = self.phases[i]
            for t in ph.times[ph.keep]:
                out += [(f"phase {i}", i, start[i] + t, t, n, "m" if n.startswith("cop") else "N")
                        for n in ph.names]
            if i == 3:
                _, _, names, units = self.impacts[3]
                out += [("swing-heel strike", 3, T2 + T3, T3, n, u) for n, u in zip(names, units)]
        t_mid = self.phases[2].times[self.mid]
        out += [("mid swing", 2, t_mid, t_mid, n, "m") for n, _, _ in self.clearance]
        return out

    def _entry_chain(self, mats, xi):
        """Per phase in step order: the Gauss step matrices S (and, for the derivatives,
        ``QU``, ``WZ``) and the feedback factors at the sample instants."""
        steps = {i: self.sens._phase_steps(i, mats) for i in STEP_ORDER}
        factors = {i: closed_loop_factors(i, self.phases[i].pieces, mats) for i in STEP_ORDER}
        salt = {i: self.pj.saltation(i, xi) for i in STEP_ORDER}
        return steps, factors, salt

    def rows(self, xi) -> ContactRows:
        """The conditions' nominal values and their gradients in the section error under ``xi``.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        ContactRows
            ``value`` (m,), ``gradient`` (m, 21) and the labels; the time it took is in
            ``self.seconds``.

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        The toe strike's rows do not depend on xi (they act at the section state itself):

        >>> from walkbmi.control.params import xi0
        >>> from walkbmi.poincare import ContactLinearization
        >>> contact = ContactLinearization(pj)
        >>> a, b = contact.rows(xi0()), contact.rows(xi0() + 0.01)
        >>> toe, ph1 = a.select("toe strike"), a.select("phase 1")
        >>> bool(np.array_equal(a.gradient[toe], b.gradient[toe]))
        True
        >>> bool(np.array_equal(a.gradient[ph1], b.gradient[ph1]))
        False
        """
        t0 = time.perf_counter()
        xi = check_xi(xi)
        G, _ = self._compute(xi, derivatives=False)
        self.seconds = time.perf_counter() - t0
        return self._rows(G)

    def rows_jacobian(self, xi) -> tuple:
        """The gradients and their derivatives with respect to xi.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        G : numpy.ndarray (m, 21)
            ``rows(xi).gradient``.
        Gbar : numpy.ndarray (m, 21, 275)
            ``Gbar[j, :, k] = d G[j] / d xi_k`` (exact for the discretized gradient); the time
            it took is in ``self.seconds``.

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        The rows of the flat-foot phase move with its own parameters (xi_2) only, and Gbar
        predicts the gradients' change for a small change of xi:

        >>> from walkbmi.control.params import phase_slices, xi0
        >>> from walkbmi.poincare import ContactLinearization
        >>> contact = ContactLinearization(pj)
        >>> G, Gbar = contact.rows_jacobian(xi0())
        >>> ph2, sl = contact.rows(xi0()).select("phase 2"), phase_slices()
        >>> bool(np.all(Gbar[ph2][:, :, sl[1]] == 0)), bool(np.all(Gbar[ph2][:, :, sl[3]] == 0))
        (True, True)
        >>> dxi = 1e-7 * np.cos(np.arange(275))     # the second-order rest is ~2e-7 of it
        >>> moved = contact.rows(xi0() + dxi).gradient
        >>> bool(np.allclose(moved - G, Gbar @ dxi, rtol=0, atol=1e-5 * np.abs(Gbar @ dxi).max()))
        True
        """
        t0 = time.perf_counter()
        xi = check_xi(xi)
        G, Gbar = self._compute(xi, derivatives=True)
        self.seconds = time.perf_counter() - t0
        return G, Gbar

    def _rows(self, G) -> ContactRows:
        lab = self._labels
        parts = [self.impacts[1][0], [v for _, v, _ in self.landing]]
        for i in STEP_ORDER:
            parts.append(self.phases[i].value[self.phases[i].keep].ravel())
            if i == 3:
                parts.append(self.impacts[3][0])
        parts.append([v for _, v, _ in self.clearance])
        value = np.concatenate(parts)
        return ContactRows(value, G, [w for w, *_ in lab], np.array([p for _, p, *_ in lab]),
                           np.array([t for _, _, t, *_ in lab]),
                           np.array([t for *_, t, _, _ in lab]), [n for *_, n, _ in lab],
                           [u for *_, u in lab])

    def _compute(self, xi, derivatives: bool):
        """Gradients (m x 21) and, with ``derivatives``, Gbar (m x 21 x 275), in row order.

        ``rho`` (28 x 21) is the state deviation per unit z at the current instant and
        ``drho`` (28 x 275 x 21) its xi-derivative; only the parameters of the phases already
        passed (``active``, a contiguous range in the step order 2, 3, 1) can be nonzero.
        """
        mats = unpack(xi)
        steps, factors, salt = self._entry_chain(mats, xi)
        pj, nz = self.pj, section.DIM
        slices = phase_slices()
        grads, dgrads = [], []
        active = slice(slices[2].start, slices[2].start)

        def emit(g, dg=None):
            grads.append(g)
            if derivatives:
                out = np.zeros((g.shape[0], nz, N_XI))
                if dg is not None:
                    out[:, :, active] = dg
                dgrads.append(out)

        def left(M, drho):
            """M @ drho for a matrix M (r x 28), over the active parameters: (r, n_a, 21)."""
            return (M @ drho.reshape(N_X, -1)).reshape(M.shape[0], -1, nz)

        def through(c, drho):
            """d(c rho) for fixed rows c (r x 28): (r, 21, n_a)."""
            return left(c, drho).transpose(0, 2, 1)

        # toe strike at x* (the section state itself): no xi
        _, dg1, _, _ = self.impacts[1]
        emit(dg1 @ pj.T)
        emit(np.array([d for _, _, d in self.landing]) @ pj.T)
        rho = pj.D12 @ pj.T  # entry deviation of phase 2 per unit z (28 x 21)
        drho = np.zeros((N_X, 0, nz))
        mid_rho = mid_drho = None
        for i in STEP_ORDER:
            ph, f = self.phases[i], factors[i]
            S, QU, WZ = steps[i]
            sl = slices[i]
            if derivatives:  # this phase's parameters join the active range
                lo, hi = min(active.start, sl.start), max(active.stop, sl.stop)
                grown = np.zeros((N_X, hi - lo, nz))
                grown[:, active.start - lo:active.stop - lo] = drho
                drho, active = grown, slice(lo, hi)
            own = slice(sl.start - active.start, sl.stop - active.start)  # within active
            n_steps = S.shape[0]
            for n in range(n_steps + 1):
                if n == n_steps:  # the guard crossing
                    rho = salt[i] @ rho
                    if derivatives:
                        drho = left(salt[i], drho)
                c = ph.g_x[n] + ph.g_u[n] @ f.Gx[n]
                if ph.keep[n]:
                    dg = None
                    if derivatives:
                        dg = through(c, drho)
                        dGx = _expand(i, f.Ug[n], f.Wr[n])  # (n_p, 8, 28) d Gamma_x / d xi_i
                        dg[:, :, own] += ((ph.g_u[n] @ dGx) @ rho).transpose(1, 2, 0)
                    emit(c @ rho, dg)
                if i == 2 and n == self.mid:
                    mid_rho, mid_drho = rho, drho
                if n < n_steps:
                    if derivatives:
                        step = left(S[n], drho)
                        for s in range(3):  # dS_n rho = sum_stages (Q U)(W Z rho), rank 1
                            V = np.zeros((WZ.shape[2], N_X))
                            V[:, :nz] = WZ[n, s] @ rho  # padded to the 28 columns of _expand
                            step[:, own] += _expand(i, QU[n, s], V)[:, :, :nz].transpose(1, 0, 2)
                        drho = step
                    rho = S[n] @ rho
            if i == 3:  # the heel strike at the guard crossing, then its reset
                _, dg3, _, _ = self.impacts[3]
                emit(dg3 @ rho, through(dg3, drho) if derivatives else None)
                rho = pj.D31 @ rho
                if derivatives:
                    drho = left(pj.D31, drho)
        Jc = np.array([d for _, _, d in self.clearance])
        if derivatives:  # phase 2's parameters only, at mid swing
            mid = np.zeros((N_X, active.stop - active.start, nz))
            mid[:, slices[2].start - active.start:slices[2].stop - active.start] = mid_drho
            mid_drho = mid
        emit(Jc @ mid_rho, through(Jc, mid_drho) if derivatives else None)
        G = np.concatenate(grads)
        return G, (np.concatenate(dgrads) if derivatives else None)


_WRENCH_FUNCTIONS: dict = {}


def _cached_wrench_function(support, k, normal, ratio, margin):
    key = (support, k, normal, ratio, margin)
    if key not in _WRENCH_FUNCTIONS:
        _WRENCH_FUNCTIONS[key] = _wrench_condition_function(support, k, normal, ratio, margin)
    return _WRENCH_FUNCTIONS[key]


def _cached_impact_function(model, impact, limits):
    cache = model.__dict__.setdefault("_impact_condition_functions", {})
    key = (impact.name, limits)
    if key not in cache:
        cache[key] = _impact_function(model, impact, limits)
    return cache[key]
