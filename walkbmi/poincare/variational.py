"""The Jacobian A(xi) of the Poincare map by variational equations (no finite differences).

Along the invariant orbit every state, input, switching time and guard crossing is independent
of xi (Assumption 3), so the closed-loop Jacobian splits into xi-independent pieces computed once
per orbit point and a small xi-dependent product:

    df_cl/dx = F_x + F_u Gamma_x(xi),   Gamma_x = -(H E_u)^-1 H W        (phases 1, 3)

with ``F_x, F_u`` the open-loop Jacobians at the nominal input (implicit differentiation of the
constrained dynamics (2)-(3): recursive Newton-Euler and contact Jacobians, one 20x20 KKT solve),
``E_u = (I - q_d' e_y^T) dqdd/du`` and ``W = d/dx [e_dd + K_D/eps e_d + K_P/eps^2 e]`` for the
error ``e = q - q_d(theta)`` (the outputs are ``y = H e``). Phase 2 adds the ankle law (13).

The state-transition matrix of each phase solves ``Phi' = (df_cl/dx) Phi`` along the recorded
orbit; at each guard the saltation projection ``I - f^- grad g^T / (grad g . f^-)`` (the
gradient by AD of the guard's one SX expression, :mod:`walkbmi.hybrid.guards`) and the reset
Jacobian (AD of the impact map and relabeling, :mod:`walkbmi.hybrid.impacts`) follow.
``Gamma_x`` and the rank-1 factors of its xi-derivatives come from one batched function,
:func:`closed_loop_factors`, which the sensitivity uses too. The 28x28 monodromy
``M = Pi_1 Phi_1 DDelta_31 Pi_3 Phi_3 Pi_2 Phi_2 DDelta_12`` maps into the section's tangent
space (rank at most 21; its nonzero spectrum is A's); ``A = E M T`` in the 21 section
coordinates.

**The ground-height input** ``w`` of :func:`walkbmi.poincare.poincare_map` (the heel strike
at height ``w``, then the robot lowered by ``w``) moves the swing-heel-strike guard, not the
flows. Its crossing time changes by ``dt/dw = 1 / hdot`` (``hdot = grad g_3 . f_3^-``, the swing
heel's vertical speed at the strike), so the pre-impact state by ``f_3^- / hdot``; the impact
maps that through ``DDelta_31`` and the lowering subtracts ``e_z``. The heel-roll flow (closed
loop autonomous: phase-based) then carries this start perturbation to the section, where its
saltation projection removes the shift along the flow (the ``- f_1^+ dt/dw`` term of a
fixed-time saltation jump), so

    B = E Pi_1 Phi_1 b,   b = DDelta_31 f_3^- / hdot - e_z

(21x1, :meth:`PoincareJacobian.disturbance_jacobian`). On the invariant orbit ``f_3^-``,
``hdot`` and ``DDelta_31`` do not depend on xi: only ``Phi_1`` does, so ``dB/dxi`` is nonzero
for the heel-roll outputs ``H1`` alone (:meth:`walkbmi.poincare.Sensitivity.compute_disturbance`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.integrate import solve_ivp

from walkbmi.control.params import ANKLE_INPUT, check_xi, unpack
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.coordinates import IDX, N_Q, N_U, NON_TRANSLATIONAL
from walkbmi.hybrid.linearization import OpenLoopLinearization, saltation
from walkbmi.poincare import section
from walkbmi.poincare.map import poincare_map

N_X = 2 * N_Q
REM = [j for j in range(N_U) if j != ANKLE_INPUT]


class Linearization(OpenLoopLinearization):
    """xi-independent Jacobian pieces along an orbit's closed loop.

    Parameters
    ----------
    closed_loop : walkbmi.control.virtual.ClosedLoop
        Its model, hybrid model, desired evolution and gains give the pieces.

    Examples
    --------
    The pieces at the orbit's section state; with them and the unpacked xi the closed-loop
    state matrix matches central differences of the compiled closed loop ``f_cl,1``:

    >>> from walkbmi.control.params import unpack, xi0
    >>> from walkbmi.poincare import Linearization
    >>> lin = Linearization(orbit.closed_loop)
    >>> pieces = lin.pieces(1, orbit.x_star)
    >>> A = lin.closed_loop_jacobian(1, pieces, unpack(xi0()))
    >>> f, x, h = orbit.closed_loop.rhs(1), orbit.x_star, 1e-6
    >>> A_fd = np.array([f(x + h * e, xi0())[0] - f(x - h * e, xi0())[0]
    ...                  for e in np.eye(28)]).T / (2 * h)
    >>> bool(np.allclose(A, A_fd, rtol=0, atol=1e-6 * np.abs(A).max()))
    True
    """

    def __init__(self, closed_loop):
        super().__init__(closed_loop.hybrid)
        self.cl = closed_loop

    def pieces(self, i, x):
        """(F_x 28x28, F_u 28x8, W 14x28, E_u 14x8, extra) at an orbit state x.

        Parameters
        ----------
        i : int
            Phase.
        x : array_like (28,)
            A state of the orbit (where the nominal input is ``Gamma_i(x, xi0)``).

        Returns
        -------
        tuple
            ``F_x`` (28, 28) and ``F_u`` (28, 8), the open-loop state Jacobians; ``W`` (14, 28)
            and ``E_u`` (14, 8), the error dynamics' pieces (see the module docstring); and, in
            phase 2, ``extra = (u_A*'(theta), x_d2'(theta))`` for the ankle law (13), else
            None.

        Examples
        --------
        >>> pieces = pj.lin.pieces(1, orbit.x_star)
        >>> [p.shape for p in pieces[:4]], pieces[4]
        ([(28, 28), (28, 8), (14, 28), (14, 8)], None)
        """
        d = self.cl.desired
        th, thd = x[THETA_INDEX], x[N_Q + THETA_INDEX]
        u = self.cl.control(i, x, self._xi0)
        Fq, Fu, qdd = self.open_loop(i, x, u)
        d1, d2, d3 = (d.q_d[i](th, k) for k in (1, 2, 3))
        ey = np.zeros(N_Q)
        ey[THETA_INDEX] = 1.0
        P = np.eye(N_Q) - np.outer(d1, ey)
        g = self.cl.gains
        thdd = qdd[THETA_INDEX]
        e_x = np.hstack([P, np.zeros((N_Q, N_Q))])
        ed_x = np.hstack([-thd * np.outer(d2, ey), P])
        edd_x = P @ Fq
        edd_x[:, :N_Q] -= np.outer(d2 * thdd + d3 * thd**2, ey)
        edd_x[:, N_Q:] -= 2 * thd * np.outer(d2, ey)
        W = edd_x + g.kd / g.eps * ed_x + g.kp / g.eps**2 * e_x
        Eu = P @ Fu
        F_x = np.zeros((N_X, N_X))
        F_x[:N_Q, N_Q:] = np.eye(N_Q)
        F_x[N_Q:] = Fq
        F_u = np.vstack([np.zeros((N_Q, N_U)), Fu])
        extra = None
        if i == 2:  # d u_A / dx pieces: u_A*'(theta) and x_d2'(theta)
            rate = d.theta_rate[2](th)[0]
            rate1 = d.theta_rate[2](th, 1)[0]
            xd_prime = np.concatenate([d1, d2 * rate + d1 * rate1])
            extra = (d.u_ankle(th, 1)[0], xd_prime)
        return F_x, F_u, W, Eu, extra

    @cached_property
    def _xi0(self):
        from walkbmi.control.params import xi0

        return xi0()

    def closed_loop_jacobian(self, i, pieces, mats):
        """``df_cl/dx`` (28x28) at one node from its :meth:`pieces` and the unpacked xi
        matrices (:func:`closed_loop_factors` for a batch of one).

        Parameters
        ----------
        i : int
            Phase.
        pieces : tuple
            The node's :meth:`pieces`.
        mats : dict
            The unpacked xi matrices (:func:`walkbmi.control.params.unpack`).

        Returns
        -------
        numpy.ndarray (28, 28)
            ``F_x + F_u Gamma_x(xi)``.

        Examples
        --------
        >>> from walkbmi.control.params import unpack, xi0
        >>> lin = pj.lin
        >>> lin.closed_loop_jacobian(1, lin.pieces(1, orbit.x_star), unpack(xi0())).shape
        (28, 28)
        """
        return closed_loop_factors(i, stack_pieces([pieces]), mats).A[0]


PIECE_NAMES = ("F_x", "F_u", "W", "Eu")
#: the state columns of K2 that are free parameters (the non-translational angles and rates)
K2_COLUMNS = tuple(NON_TRANSLATIONAL) + tuple(N_Q + j for j in NON_TRANSLATIONAL)


def stack_pieces(nodes) -> dict:
    """Node pieces (each the tuple of :meth:`Linearization.pieces`) stacked along a leading
    node axis: ``F_x, F_u, W, Eu`` and, in phase 2, ``uA_prime`` and ``xd_prime``."""
    st = {name: np.array([p[k] for p in nodes]) for k, name in enumerate(PIECE_NAMES)}
    if nodes[0][4] is not None:
        st["uA_prime"] = np.array([float(np.asarray(p[4][0]).item()) for p in nodes])
        st["xd_prime"] = np.array([p[4][1] for p in nodes])
    return st


@dataclass
class ClosedLoopFactors:
    """The closed-loop state matrix at a batch of m orbit nodes and the rank-1 factors of its
    parameter derivatives (see :func:`closed_loop_factors`)."""

    A: np.ndarray  # m x 28 x 28, df_cl/dx = F_x + F_u Gamma_x
    Gx: np.ndarray  # m x 8 x 28, Gamma_x
    Ug: np.ndarray  # m x 8 x n_u, input directions of d Gamma_x
    U: np.ndarray  # m x 28 x n_u, F_u Ug: state directions of d(df_cl/dx)
    Wr: np.ndarray  # m x n_r x 28, the rows of the rank-1 terms


def closed_loop_factors(i, st, mats) -> ClosedLoopFactors:
    """Gamma_x, ``df_cl/dx = F_x + F_u Gamma_x`` and the rank-1 factors of their xi-derivatives,
    batched over orbit nodes (the one source of the feedback's state gain).

    Phases 1, 3 (outputs ``H``, ``Gamma_x = -(H E)^-1 H W``): ``d Gamma_x / dH[r, c] =
    Ug[:, r] (x) Wr[c]`` with ``Ug = -(H E)^-1`` and ``Wr = R[3:]``, ``R = W + E Gamma_x``
    (xi index ``k = c * 8 + r``). Phase 2 (``H2`` on the seven inputs other than the stance
    ankle, the ankle law (13) with gain ``K2``): ``r < 7, c < 11`` for H2 (``k = c * 7 + r``),
    and ``r = 7`` with row ``Wr[11 + k']`` for K2 entry ``k'`` (column ``K2_COLUMNS[k']``).
    The derivative of ``df_cl/dx`` is ``U[:, r] (x) Wr[c]`` with ``U = F_u Ug``.

    Parameters
    ----------
    i : int
        Phase.
    st : dict
        Node pieces stacked by :func:`stack_pieces` (m nodes).
    mats : dict
        The unpacked xi matrices (:func:`walkbmi.control.params.unpack`).

    Returns
    -------
    ClosedLoopFactors

    Examples
    --------
    The three Gauss nodes of the first step of each phase (``pj.nodes``): phases 1 and 3 have
    8 x 11 output parameters (11 rows ``Wr``), phase 2 has 7 x 11 for ``H2`` and 22 for ``K2``
    (33 rows).

    >>> from walkbmi.control.params import unpack, xi0
    >>> from walkbmi.poincare import closed_loop_factors
    >>> from walkbmi.poincare.variational import stack_pieces
    >>> f = closed_loop_factors(1, stack_pieces(pj.nodes[1][0]), unpack(xi0()))
    >>> f.A.shape, f.Gx.shape, f.Wr.shape
    ((3, 28, 28), (3, 8, 28), (3, 11, 28))
    >>> closed_loop_factors(2, stack_pieces(pj.nodes[2][0]), unpack(xi0())).Wr.shape
    (3, 33, 28)
    """
    F_x, F_u, W, Eu = st["F_x"], st["F_u"], st["W"], st["Eu"]
    m = F_x.shape[0]
    if i != 2:
        H = mats[f"H{i}"]
        Ug = -np.linalg.inv(H @ Eu)
        Gx = Ug @ (H @ W)
        Wr = (W + Eu @ Gx)[:, 3:]
    else:
        H, K2 = mats["H2"], mats["K2"]
        e_th = np.zeros(N_X)
        e_th[THETA_INDEX] = 1.0
        P = np.eye(N_X) - st["xd_prime"][:, :, None] * e_th
        duA = st["uA_prime"][:, None] * e_th - np.einsum("b,mbc->mc", K2[0], P)  # (13)'s gain
        E_rem, E_A = Eu[:, :, REM], Eu[:, :, ANKLE_INPUT]
        Minv = np.linalg.inv(H @ E_rem)
        Wt = W + E_A[:, :, None] * duA[:, None, :]
        Gx = np.zeros((m, N_U, N_X))
        Gx[:, REM], Gx[:, ANKLE_INPUT] = -Minv @ (H @ Wt), duA
        Ug = np.zeros((m, N_U, N_U))
        Ug[:, REM, :N_U - 1] = -Minv
        Ug[:, ANKLE_INPUT, N_U - 1] = 1.0  # K2 moves the ankle input, the others follow
        Ug[:, REM, N_U - 1] = -np.einsum("mab,mb->ma", Minv, E_A @ H.T)
        Wr = np.concatenate([(Wt + E_rem @ Gx[:, REM])[:, 3:], -P[:, list(K2_COLUMNS)]], axis=1)
    return ClosedLoopFactors(F_x + F_u @ Gx, Gx, Ug, F_u @ Ug, Wr)


_S15 = np.sqrt(15.0)
GAUSS_C = np.array([0.5 - _S15 / 10, 0.5, 0.5 + _S15 / 10])
GAUSS_B = np.array([5 / 18, 4 / 9, 5 / 18])
GAUSS_A = np.array([[5 / 36, 2 / 9 - _S15 / 15, 5 / 36 - _S15 / 30],
                    [5 / 36 + _S15 / 24, 2 / 9, 5 / 36 - _S15 / 24],
                    [5 / 36 + _S15 / 30, 2 / 9 + _S15 / 15, 5 / 36]])


class PoincareJacobian:
    """A(xi) on an orbit: ``jacobian(xi)`` returns A (21x21), ``monodromy(xi)`` the 28x28 M,
    ``disturbance_jacobian(xi)`` the ground-height input's B (21x1), ``jacobians(xi)`` both.

    The xi-independent pieces are evaluated once, at the nodes of a 3-stage Gauss-Legendre
    (order 6) discretization of each phase that steps exactly onto the breakpoints of the
    desired evolution (where the nominal inputs have kinks); for each xi only the small product
    ``F_x + F_u Gamma_x(xi)`` and one 84x84 linear solve per step remain.

    Parameters
    ----------
    closed_loop : walkbmi.control.virtual.ClosedLoop
        The closed loop whose invariant orbit passes through ``x_star``.
    x_star : array_like (28,)
        The orbit's state on S_{1->2} (just before toe strike).
    substeps : int
        Gauss steps per interval of the desired evolution.
    method : {"gauss", "adaptive"}
        ``"adaptive"`` integrates the variational equations with DOP853 instead (slow; a check).
    rtol : float
        Tolerance of the adaptive method.

    Examples
    --------
    One Gauss step per interval (0.6 s to set up; the default 4 takes about 3 s) already gives
    the spectral radius of A(xi0) to 4e-5:

    >>> from walkbmi.control.params import xi0
    >>> from walkbmi.poincare import PoincareJacobian
    >>> coarse = PoincareJacobian(orbit.closed_loop, orbit.x_star, substeps=1)
    >>> A = coarse.jacobian(xi0())
    >>> A.shape, round(max(abs(np.linalg.eigvals(A))), 4)
    ((21, 21), 1.0005)
    >>> rho = max(abs(np.linalg.eigvals(pj.jacobian(xi0()))))    # substeps=4
    >>> abs(max(abs(np.linalg.eigvals(A))) - rho) < 1e-4
    True
    """

    def __init__(self, closed_loop, x_star, substeps: int = 4, method: str = "gauss",
                 rtol: float = 1e-9):
        t0 = time.perf_counter()
        self.cl = closed_loop
        self.x_star = np.asarray(x_star, dtype=float)
        self.model = self.cl.model
        hybrid = self.cl.hybrid
        self.lin = Linearization(self.cl)
        self.method, self.rtol = method, rtol
        self.seconds = None  # of the last jacobian() call
        self._xi0 = self.lin._xi0
        _, self.record = poincare_map(self.cl, self.x_star, self._xi0, record=True)
        self.T = section.tangent_basis(self.model, self.x_star)
        self.D12 = hybrid.impacts[1].jacobian(self.x_star)
        self.D31 = hybrid.impacts[3].jacobian(self.record["x_minus"][3])
        self.guard = {}
        for i in (1, 2, 3):
            x_end = self.record["x_minus"][i]
            self.guard[i] = (x_end, hybrid.guards[i].gradient(x_end))
        self.steps, self.nodes, self.stacked = {}, {}, {}
        if method == "gauss":
            for i in (1, 2, 3):
                cuts = self._break_times(i)
                grid = np.concatenate([np.linspace(a, b, substeps + 1)[:-1]
                                       for a, b in zip(cuts[:-1], cuts[1:])] + [[cuts[-1]]])
                h = np.diff(grid)
                self.steps[i] = h
                sol = self.record["sol"][i]
                self.nodes[i] = [[self.lin.pieces(i, sol.sol(t + c * hk)) for c in GAUSS_C]
                                 for t, hk in zip(grid[:-1], h)]
                self.stacked[i] = stack_pieces([p for step in self.nodes[i] for p in step])
        self.setup_seconds = time.perf_counter() - t0

    @classmethod
    def from_orbit(cls, orbit, **kw) -> "PoincareJacobian":
        """The Jacobian on ``orbit`` (an :class:`Orbit`: its closed loop and fixed point).

        Parameters
        ----------
        orbit : Orbit
        **kw
            ``substeps``, ``method``, ``rtol`` of the constructor.

        Returns
        -------
        PoincareJacobian

        Examples
        --------
        >>> from walkbmi.poincare import PoincareJacobian
        >>> coarse = PoincareJacobian.from_orbit(orbit, substeps=1)
        >>> bool(np.array_equal(coarse.x_star, orbit.x_star)), coarse.method
        (True, 'gauss')
        """
        return cls(orbit.closed_loop, orbit.x_star, **kw)

    def saltation(self, i, xi) -> np.ndarray:
        """The saltation projection ``I - f^- grad g^T / (grad g . f^-)`` at phase i's guard
        (xi-independent on the invariant orbit, where f_cl equals the nominal vector field).

        Parameters
        ----------
        i : int
            Phase.
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        numpy.ndarray (28, 28)
            A projection (rank 27) whose range is tangent to the guard.

        Examples
        --------
        >>> from walkbmi.control.params import xi0
        >>> P = pj.saltation(1, xi0())
        >>> grad = pj.guard[1][1]                       # the toe-strike guard's gradient
        >>> bool(np.allclose(P @ P, P)), bool(np.abs(grad @ P).max() < 1e-12)
        (True, True)
        """
        x_end, g = self.guard[i]
        return saltation(self.cl.rhs(i)(x_end, xi)[0], g)

    def _break_times(self, i):
        """Phase times at which theta crosses the desired evolution's breakpoints."""
        from scipy.optimize import brentq

        sol = self.record["sol"][i]
        T = self.record["duration"][i]
        th = lambda t: sol.sol(t)[THETA_INDEX]  # noqa: E731
        cuts = [0.0]
        for b in self.cl.desired.q_d[i].breaks[1:-1]:
            if th(0.0) < b < th(T):
                cuts.append(brentq(lambda t: th(t) - b, 0.0, T, xtol=1e-15))
        cuts.append(T)
        return np.array(sorted(cuts))

    def _transition_gauss(self, i, mats):
        Phi = np.eye(N_X)
        a_kron = np.kron(GAUSS_A, np.eye(N_X))
        A_nodes = closed_loop_factors(i, self.stacked[i], mats).A
        for n, h in enumerate(self.steps[i]):
            As = A_nodes[3 * n:3 * n + 3]
            Ablk = np.zeros((3 * N_X, 3 * N_X))
            for j, Aj in enumerate(As):
                Ablk[j * N_X:(j + 1) * N_X, j * N_X:(j + 1) * N_X] = Aj
            rhs = np.vstack([Aj @ Phi for Aj in As])
            K = np.linalg.solve(np.eye(3 * N_X) - h * Ablk @ a_kron, rhs)
            Phi = Phi + h * sum(GAUSS_B[j] * K[j * N_X:(j + 1) * N_X] for j in range(3))
        return Phi

    def _transition_adaptive(self, i, mats):
        sol = self.record["sol"][i]
        lin = self.lin

        def rhs(t, phi):
            A = lin.closed_loop_jacobian(i, lin.pieces(i, sol.sol(t)), mats)
            return (A @ phi.reshape(N_X, N_X)).ravel()

        phi = np.eye(N_X).ravel()
        cuts = self._break_times(i)
        for a, b in zip(cuts[:-1], cuts[1:]):
            phi = solve_ivp(rhs, (a, b), phi, method="DOP853", rtol=self.rtol,
                            atol=self.rtol).y[:, -1]
        return phi.reshape(N_X, N_X)

    def _phase_map(self, i, mats, xi):
        Phi = (self._transition_gauss if self.method == "gauss"
               else self._transition_adaptive)(i, mats)
        return self.saltation(i, xi) @ Phi

    def monodromy(self, xi):
        """The 28x28 linearization of P in the ambient state space (rank at most 21).

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        numpy.ndarray (28, 28)
            ``M = Pi_1 Phi_1 DDelta_31 Pi_3 Phi_3 Pi_2 Phi_2 DDelta_12``; its nonzero spectrum
            is A's.

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        >>> from walkbmi.control.params import xi0
        >>> M = pj.monodromy(xi0())
        >>> rho_M = max(abs(np.linalg.eigvals(M)))
        >>> rho_A = max(abs(np.linalg.eigvals(pj.jacobian(xi0()))))
        >>> M.shape, bool(np.isclose(rho_M, rho_A))
        ((28, 28), True)
        """
        return self._monodromy(self._phase_maps(check_xi(xi)))

    def _phase_maps(self, xi) -> dict:
        """Each phase's map ``Pi_i Phi_i`` (saltation included), by phase."""
        mats = unpack(xi)
        return {i: self._phase_map(i, mats, xi) for i in (2, 3, 1)}

    def _monodromy(self, maps):
        return maps[1] @ self.D31 @ maps[3] @ maps[2] @ self.D12

    def jacobian(self, xi):
        """A(xi), 21x21, in the coordinates of :mod:`walkbmi.poincare.section`.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        numpy.ndarray (21, 21)
            ``E M T``: the section rows of the monodromy times the section's tangent basis.
            The time it took is in ``self.seconds``.

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        The packaged orbit is stable under the shape-only parameters xi0:

        >>> from walkbmi.control.params import xi0
        >>> A = pj.jacobian(xi0())
        >>> A.shape, round(max(abs(np.linalg.eigvals(A))), 4)
        ((21, 21), 1.0005)
        """
        t0 = time.perf_counter()
        M = self.monodromy(xi)
        A = M[list(section.COORDS)] @ self.T
        self.seconds = time.perf_counter() - t0
        return A

    def heel_strike_jump(self, xi) -> np.ndarray:
        """``b = dx_1(0) / dw`` (28,): the heel-roll start's change per metre of ground height.

        ``DDelta_31 f_3^- / hdot - e_z`` (module doc): the strike ``dt/dw = 1 / hdot`` earlier
        or later, through the impact, and the lowering of the robot by ``w``.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters (``f_3^-`` is the closed loop's; on the invariant orbit the
            nominal field, the same for every xi).

        Returns
        -------
        numpy.ndarray (28,)

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        The post-impact configuration of the stance heel moves with the ground: along ``b``
        the new stance heel stays at the origin (it is re-origined after the strike):

        >>> from walkbmi.control.params import xi0
        >>> b = pj.heel_strike_jump(xi0())
        >>> x1 = pj.record["x_plus"][1]                  # the heel-roll start on the orbit
        >>> Jh = pj.model.point_jacobian("st_h", x1[:14])
        >>> b.shape, bool(np.abs(Jh @ b[:14]).max() < 1e-9)
        ((28,), True)
        """
        xi = check_xi(xi)
        x_end, grad = self.guard[3]
        f = self.cl.rhs(3)(x_end, xi)[0]
        hdot = float(grad @ f)  # the swing heel's vertical speed at the strike (< 0)
        b = self.D31 @ f / hdot
        b[IDX["z"]] -= 1.0
        return b

    def jacobians(self, xi):
        """(A, B) at xi: ``A = dP/dx`` (21x21) and ``B = dP/dw`` (21x1) on the section.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        A : numpy.ndarray (21, 21)
            As :meth:`jacobian`.
        B : numpy.ndarray (21, 1)
            As :meth:`disturbance_jacobian` (the heel-roll map is computed once for both).

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        >>> from walkbmi.control.params import xi0
        >>> A, B = pj.jacobians(xi0())
        >>> A.shape, B.shape, bool(np.array_equal(A, pj.jacobian(xi0())))
        ((21, 21), (21, 1), True)
        """
        t0 = time.perf_counter()
        xi = check_xi(xi)
        maps = self._phase_maps(xi)
        A = self._monodromy(maps)[list(section.COORDS)] @ self.T
        B = self._disturbance(maps[1], xi)
        self.seconds = time.perf_counter() - t0
        return A, B

    def _disturbance(self, M1, xi):
        """B = E M1 b from the heel-roll map ``M1`` (:meth:`heel_strike_jump`)."""
        return (M1 @ self.heel_strike_jump(xi))[list(section.COORDS)][:, None]

    def disturbance_jacobian(self, xi) -> np.ndarray:
        """B(xi) = dP/dw (21x1): the section state's change per metre of ground height.

        ``w`` is the height of the next heel strike above the stance tile
        (:func:`walkbmi.poincare.poincare_map`); ``B = E Pi_1 Phi_1 b`` (module doc,
        :meth:`heel_strike_jump`), in the coordinates of :mod:`walkbmi.poincare.section`.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        numpy.ndarray (21, 1)

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        Against central differences of the disturbed map (0.1 mm up and down):

        >>> from walkbmi.control.params import xi0
        >>> from walkbmi.poincare import poincare_map
        >>> from walkbmi.poincare.section import COORDS
        >>> B = pj.disturbance_jacobian(xi0())
        >>> P = lambda w: poincare_map(orbit.closed_loop, orbit.x_star, xi0(), w=w)[list(COORDS)]
        >>> fd = (P(1e-4) - P(-1e-4)) / 2e-4
        >>> B.shape, bool(np.linalg.norm(B[:, 0] - fd) < 1e-3 * np.linalg.norm(fd))
        ((21, 1), True)
        """
        xi = check_xi(xi)
        return self._disturbance(self._phase_map(1, unpack(xi), xi), xi)
