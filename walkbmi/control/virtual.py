"""Virtual-constraint controllers Gamma_i(x, xi) (paper Section III-C, equations (8)-(13)).

Outputs ``y_i = H_i (q - q_d,i(theta))``. With ``qdd = a(x) + b(x) u`` the phase's input-affine
dynamics and ``theta = q_y``,

    ydd = H (I - q_d' e_y^T)(a + b u) - H q_d'' thetadot^2 = L_f^2 y + L_g L_f y u.

Phases 1 and 3 (8 outputs): the I-O linearizing law (9),
``u = -(L_g L_f y)^-1 (L_f^2 y + K_D/eps L_f y + K_P/eps^2 y)``.
Phase 2 (7 outputs; fully actuated): the stance ankle torque is
``u_A = u_A*(theta) - K_2 (x - x_d,2(theta))`` (13) and the other seven inputs zero ``y_2`` by
(12) whatever ``u_A`` is. Every Gamma_i equals the nominal input on the orbit for every xi
(Assumption 3), because the orbit has ``q = q_d(theta)`` in all coordinates.

The closed loop ``f_cl,i(x, xi) = f_i(x) + g_i(x) Gamma_i(x, xi)`` is one CasADi SX expression in
``(x, xi)``, so its Jacobians (variational equations) and mixed second derivatives (sensitivity)
are exact by AD.

The desired evolution enters that expression as a third symbol, not as constants. Symbolically
(:meth:`ClosedLoop.sx_closed_loop`) it is the fit's whole parameter vector ``p``
(:meth:`walkbmi.control.DesiredEvolution.parameters`); the compiled functions take one piece's
coefficients instead (:mod:`walkbmi.control.pieces`), and :class:`PieceFunction` passes the piece
that holds ``x``'s ``theta``. The generated C then depends only on the model, the Chebyshev degree
and the gains, not on the number of pieces (:attr:`ClosedLoop.piece_hash`): it compiles once per
model, and every fit (both rounds of the orbit, every gait and mesh) reuses it. One compiled
function per phase serves the closed loop that the integrators call (:meth:`ClosedLoop.rhs`,
:meth:`ClosedLoop.rhs_casadi`), the controller and the contact forces
(:meth:`ClosedLoop.control_and_outputs`, :meth:`ClosedLoop.control_and_forces`): the flow
computes all of them on its way, so one library holds them at the cost of one. Callers still
call ``rhs(i)(x, xi)``.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction, compile_all
from walkbmi.control.desired import DesiredEvolution
from walkbmi.control.params import ANKLE_INPUT, N_XI, check_xi, unpack
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.control.pieces import PhasePieces
from walkbmi.coordinates import N_Q, N_U


class SingularDecouplingError(RuntimeError):
    """The decoupling matrix L_g L_f y is singular: the outputs do not have relative degree 2.

    Raised by :meth:`ClosedLoop.control` (so by the simulators' feedback) for outputs ``H_i``
    with ``H_i E_u`` singular.

    Examples
    --------
    Outputs that all measure the same joint:

    >>> from walkbmi.control import pack, unpack, xi0
    >>> from walkbmi.control.virtual import SingularDecouplingError
    >>> mats = unpack(xi0())
    >>> mats["H1"][:, 3:] = 0.0
    >>> mats["H1"][:, 4] = 1.0
    >>> try:
    ...     orbit.closed_loop.control(1, orbit.x_star, pack(mats["H1"], mats["H2"],
    ...                                                     mats["K2"], mats["H3"]))
    ... except SingularDecouplingError as err:
    ...     print(str(err)[:55])
    phase 1: decoupling matrix L_g L_f y_1 is singular (sig
    """


@dataclass(frozen=True)
class GainSettings:
    """Output dynamics ``ydd + K_D/eps ydot + K_P/eps^2 y = 0`` (critically damped default,
    time constant ``eps``).

    Parameters
    ----------
    eps : float
        Time constant (s) of the output dynamics.
    kp, kd : float
        Proportional and derivative gains before the scaling by ``eps``.

    Examples
    --------
    >>> from walkbmi.control.virtual import GainSettings
    >>> g = GainSettings()
    >>> round(g.kp / g.eps**2, 9), round(g.kd / g.eps, 9)   # a double pole at -1/eps
    (25.0, 10.0)
    """

    # 0.2 s, not the 0.05 s of the first designs: the softer outputs keep perturbed walks
    # admissible (the basin's failures are flat-foot CoP excursions right after toe strike,
    # driven by how hard the outputs correct the error), and the BMI still reaches rho 0.73
    # from an orbit that is unstable with shape-only outputs (README, Robustness)
    eps: float = 0.2
    kp: float = 1.0
    kd: float = 2.0

    @classmethod
    def with_eps(cls, eps) -> "GainSettings":
        """The default gains with the time constant ``eps``, checked.

        Parameters
        ----------
        eps : float
            Time constant (s) of the output dynamics.

        Returns
        -------
        GainSettings

        Raises
        ------
        ValueError
            If ``eps`` is not a finite number > 0.

        Examples
        --------
        >>> from walkbmi.control.virtual import GainSettings
        >>> GainSettings.with_eps(0.05).eps
        0.05
        >>> GainSettings.with_eps(-1.0)
        Traceback (most recent call last):
        ...
        ValueError: eps (the outputs' time constant) must be finite and > 0 s, got -1.0
        """
        if not (isinstance(eps, (int, float)) and math.isfinite(eps) and eps > 0):
            raise ValueError(f"eps (the outputs' time constant) must be finite and > 0 s, "
                             f"got {eps!r}")
        return cls(eps=float(eps))


# Compiled functions of (x, xi, piece), by name (which holds the model hash and the piece
# hash): shared by every ClosedLoop of the same model, degree and gains in this process.
_SHARED: dict = {}


#: What each caller of a phase's one compiled function takes of its outputs
#: ``(f_cl, Gamma, L_g L_f y, y, ydot, lam)`` (:meth:`ClosedLoop._piece_function`)
FLOW_OUTPUTS = {"f_cl": (0,), "control_and_outputs": (1, 2, 3, 4), "control_and_forces": (1, 5)}


class PieceFunction:
    """A compiled function of ``(x, xi, p)``, ``p`` one piece of the desired evolution, called
    as ``fn(x, xi)``: the piece holding ``x``'s ``theta`` is bound on each call.

    Parameters
    ----------
    function : walkbmi.compiled.CompiledFunction
        Of ``(x, xi, p)``; shared by the closed loops of one degree (:attr:`ClosedLoop.piece_hash`).
    pieces : walkbmi.control.pieces.PhasePieces
        The fit's pieces of this phase.
    outputs : tuple of int, optional
        The outputs of ``function`` a call returns (default: all).

    Attributes
    ----------
    function : walkbmi.compiled.CompiledFunction
        The shared compiled function.
    pieces : walkbmi.control.pieces.PhasePieces
    name : str
        Its name.
    compiled : bool
        Whether calls go through compiled C.

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> f = orbit.closed_loop.rhs(1)
    >>> (a,) = f(orbit.x_star, xi0())
    >>> (b,) = f.function(orbit.x_star, xi0(), f.pieces.values_at(orbit.x_star))
    >>> bool(np.array_equal(a, b))
    True
    """

    def __init__(self, function: CompiledFunction, pieces, outputs=None):
        self.function = function
        self.pieces = pieces
        self.outputs = None if outputs is None else tuple(outputs)
        self.name = function.name
        self.compiled = function.compiled

    @property
    def fn(self):
        """The CasADi function of ``(x, xi, p)``."""
        return self.function.fn

    def __call__(self, x, xi):
        """Evaluate at ``(x, xi)`` on the piece holding ``x``'s ``theta``.

        Parameters
        ----------
        x : array_like (28,)
        xi : array_like (275,)

        Returns
        -------
        tuple of ndarray
            The selected outputs of :attr:`function`.
        """
        return self.function(x, xi, self.pieces.values_at(x), outputs=self.outputs)


class ClosedLoop:
    """The closed-loop vector fields of the three phases for one orbit's desired evolution.

    Parameters
    ----------
    hybrid : HybridModel
        Domains and guards (its heel-lift threshold is the desired evolution's).
    desired : DesiredEvolution
        ``q_d,i(theta)`` of the orbit, the ankle torque ``u_A*`` and the rates.
    gains : GainSettings
        The output dynamics.

    Attributes
    ----------
    x_sx, xi_sx, p_sx : casadi.SX
        The symbols of the state, of xi and of the desired evolution's parameters. An
        expression built from :meth:`sx_closed_loop` or :meth:`sx_control` holds all three: a
        function of it must take ``p_sx`` as an input and be called with :attr:`p_value`.
    p_value : ndarray
        This fit's parameter vector (:meth:`DesiredEvolution.parameters`).
    structure : walkbmi.control.desired.DesiredStructure
        The fit's structure.
    structure_hash : str
        Hash of the structure and the gains: what code compiled on the whole parameter vector
        ``p_sx`` depends on besides the model.
    piece_hash : str
        Hash of the Chebyshev degree, ``q_d``'s dimension and the gains: all the compiled
        closed-loop functions on one piece (:mod:`walkbmi.control.pieces`) depend on besides the
        model, so fits with other numbers of pieces (other gaits, other meshes) share them
        (names of compiled functions hold it and ``model.hash``).

    Raises
    ------
    ValueError
        If the fit does not fit its structure's layout (:meth:`DesiredEvolution.parameters`).

    Examples
    --------
    The closed loop of the packaged orbit; on the orbit every Gamma_i is the nominal input,
    whatever xi, so the outputs vanish there:

    >>> from walkbmi.control import xi0
    >>> from walkbmi.control.virtual import ClosedLoop
    >>> cl = ClosedLoop(orbit.closed_loop.hybrid, orbit.desired, orbit.closed_loop.gains)
    >>> u, _, y, yd = cl.control_and_outputs(1)(orbit.x_star, xi0())
    >>> u.shape, bool(np.abs(y).max() < 1e-6)
    ((8,), True)
    """

    def __init__(self, hybrid, desired, gains: GainSettings = GainSettings()):
        self.hybrid = hybrid
        self.model = hybrid.model
        self.desired = desired
        self.gains = gains
        self.x_sx = ca.vertcat(self.model.q_sx, self.model.qd_sx)
        self.xi_sx = ca.SX.sym("xi", N_XI)
        self.structure = desired.structure
        self.p_value = desired.parameters()
        self.p_value.setflags(write=False)  # the fit's values: _fingerprint hashes them
        self.p_sx = ca.SX.sym("p", self.structure.n_parameters)
        h = hashlib.sha256(f"{self.structure.key}|{self.gains!r}".encode())
        self.structure_hash = h.hexdigest()[:10]
        # a piece's symbols: the degree and the dimensions, not how many pieces a phase has
        piece = f"d{self.structure.degree}_q{self.structure.n_q}"
        self.piece_hash = hashlib.sha256(f"{piece}|{self.gains!r}".encode()).hexdigest()[:10]

    def _control_sx(self, i, d):
        """Gamma_i and its parts as SX for the desired evolution ``d`` (the symbolic twin in
        ``p_sx``, or a numeric fit: then its values are constants of the expression)."""
        m = self.model
        q, qd = m.q_sx, m.qd_sx
        f, g = self.hybrid.domains[i].sx_input_affine()
        a, b = f[N_Q:], g[N_Q:, :]
        mats = unpack(self.xi_sx)
        th, thd = q[THETA_INDEX], qd[THETA_INDEX]
        q_des, dq_des, ddq_des = d.q_d[i](th), d.q_d[i](th, 1), d.q_d[i](th, 2)
        ey = ca.DM.zeros(1, N_Q)
        ey[THETA_INDEX] = 1
        H = mats["H2"] if i == 2 else mats[f"H{i}"]
        Hth = H @ (ca.DM.eye(N_Q) - dq_des @ ey)
        y = H @ (q - q_des)
        yd = H @ (qd - dq_des * thd)
        Lf2 = Hth @ a - H @ ddq_des * thd**2
        gn = self.gains
        v = Lf2 + gn.kd / gn.eps * yd + gn.kp / gn.eps**2 * y
        if i != 2:
            A = Hth @ b
            u = -ca.solve(A, v)
        else:
            rem = [j for j in range(N_U) if j != ANKLE_INPUT]
            x_des = d.x_d(2, th)
            uA = d.u_ankle(th) - mats["K2"] @ (self.x_sx - x_des)
            A = Hth @ b[:, rem]
            urem = -ca.solve(A, v + Hth @ b[:, ANKLE_INPUT] @ uA)
            parts = []
            for j in range(N_U):
                parts.append(uA if j == ANKLE_INPUT else urem[rem.index(j)])
            u = ca.vertcat(*parts)
        return u, A, y, yd, a + b @ u

    @cached_property
    def _sx(self):
        twin = DesiredEvolution.symbolic(self.structure, self.p_sx)
        return {i: self._control_sx(i, twin) for i in (1, 2, 3)}

    def sx_closed_loop(self, i):
        """``f_cl,i(x, xi)`` (28) as SX in ``(self.x_sx, self.xi_sx, self.p_sx)``.

        A function of it takes ``p_sx`` as an input (bind :attr:`p_value` when calling it).

        Parameters
        ----------
        i : int
            Phase.

        Returns
        -------
        casadi.SX (28,)

        Examples
        --------
        >>> cl = orbit.closed_loop
        >>> f = cl.sx_closed_loop(1)
        >>> f.shape, f.is_scalar()
        ((28, 1), False)
        """
        return ca.vertcat(self.model.qd_sx, self._sx[i][4])

    def sx_closed_loop_for(self, i, desired):
        """``f_cl,i(x, xi)`` (28) as SX for another desired evolution ``desired``.

        The rollout builds each step on one piece of the desired evolution with symbolic
        coefficients (:mod:`walkbmi.control.rollout`); this is the same controller on it.

        Parameters
        ----------
        i : int
            Phase.
        desired : DesiredEvolution or alike
            Its ``q_d[i](theta, order)``, ``theta_rate[i]``, ``u_ankle`` and ``x_d`` may be
            numeric or symbolic.

        Returns
        -------
        casadi.SX (28,)
            In ``(self.x_sx, self.xi_sx)`` and the symbols of ``desired``.

        Examples
        --------
        With the loop's own (numeric) fit it is today's constant-folded closed loop:

        >>> import casadi as ca
        >>> from walkbmi.control import xi0
        >>> cl = orbit.closed_loop
        >>> f = ca.Function("f", [cl.x_sx, cl.xi_sx], [cl.sx_closed_loop_for(1, cl.desired)])
        >>> bool(np.allclose(np.asarray(f(orbit.x_star, xi0())).ravel(),
        ...                  cl.rhs(1)(orbit.x_star, xi0())[0], rtol=0, atol=1e-9))
        True
        """
        return ca.vertcat(self.model.qd_sx, self._control_sx(i, desired)[4])

    def sx_control(self, i):
        """``Gamma_i(x, xi)`` (8) as SX.

        Parameters
        ----------
        i : int
            Phase.

        Returns
        -------
        casadi.SX (8,)
            In ``(self.x_sx, self.xi_sx, self.p_sx)``.

        Examples
        --------
        >>> orbit.closed_loop.sx_control(2).shape
        (8, 1)
        """
        return self._sx[i][0]

    @cached_property
    def pieces(self):
        """Each phase's desired evolution as one symbolic piece, and this fit's pieces.

        Returns
        -------
        dict
            Phase -> :class:`walkbmi.control.pieces.PhasePieces`.
        """
        return {i: PhasePieces(self.desired, i) for i in (1, 2, 3)}

    @cached_property
    def _sx_piece(self):
        """Per phase, on one piece: ``(f_cl, Gamma, L_g L_f y, y, ydot, lam)`` in
        ``(x_sx, xi_sx, pieces[i].symbol)``; ``lam`` the contact forces under ``Gamma``."""
        out = {}
        for i in (1, 2, 3):
            u, A, y, yd, qdd = self._control_sx(i, self.pieces[i].one)
            _, _, u_sym, _, lam = self.hybrid.domains[i].sx_dynamics()
            out[i] = (ca.vertcat(self.model.qd_sx, qdd), u, A, y, yd,
                      ca.substitute(lam, u_sym, u))
        return out

    def _piece_function(self, kind, j):
        """Phase ``j``'s ``kind`` as a CasADi function of ``(x, xi, piece)``, named as its
        compiled library is: ``"fcl"`` the flow and what it computes on its way,
        ``(f_cl, Gamma, L_g L_f y, y, ydot, lam)`` (:data:`FLOW_OUTPUTS`), ``"fclJ"`` the flow
        and its Jacobian.

        Common subexpressions are merged (CasADi's ``cse``): the same operations on the same
        values, so the same results to the last bit, in about 0.85x the instructions (phase 2:
        35152 for the six outputs, against 41299 for the flow alone and 41524 for the other
        five, which were two libraries before)."""
        f = self._sx_piece[j][0]
        outs = list(self._sx_piece[j]) if kind == "fcl" else [f, ca.jacobian(f, self.x_sx)]
        return ca.Function(self._piece_name(kind, j),
                           [self.x_sx, self.xi_sx, self.pieces[j].symbol], outs, {"cse": True})

    def _piece_name(self, kind, j):
        return f"{kind}{j}_{self.model.hash}_{self.piece_hash}"

    def _compiled(self, kind, i, outputs=None):
        """Phase ``i``'s compiled ``kind`` (:meth:`_piece_function`), called on the piece of
        ``x``, returning ``outputs`` (indices; default all). The first call compiles the three
        phases together, in parallel; every closed loop of the same model, degree and gains
        shares it."""
        cache = self.__dict__.setdefault("_cfun", {})
        name = (kind, i, outputs)
        if name not in cache:
            keys = {(kind, j): (self._piece_name(kind, j), self.model._compile)
                    for j in (1, 2, 3)}
            missing = [kj for kj, key in keys.items() if key not in _SHARED]
            if missing:
                fns = [self._piece_function(k, j) for k, j in missing]
                for kj, compiled in zip(missing, compile_all(fns, compile=self.model._compile)):
                    _SHARED[keys[kj]] = compiled
            cache[name] = PieceFunction(_SHARED[keys[kind, i]], self.pieces[i], outputs)
        return cache[name]

    @cached_property
    def _fingerprint(self):
        """Identifies the fit (its values) and the gains: xi files and checkpoints record it."""
        h = hashlib.sha256()
        for k, v in sorted(self.desired.to_arrays().items()):
            h.update(k.encode())
            h.update(np.ascontiguousarray(v).tobytes())
        h.update(repr(self.gains).encode())
        return h.hexdigest()[:10]

    def rhs(self, i):
        """Compiled ``(x, xi) -> f_cl,i``.

        Parameters
        ----------
        i : int
            Phase.

        Returns
        -------
        PieceFunction
            Called as ``rhs(x, xi)``, it returns a one-tuple ``(f_cl,i,)``; compiled once per
            model, degree and gains (any fit, whatever its number of pieces, shares it).

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> (f,) = orbit.closed_loop.rhs(1)(orbit.x_star, xi0())
        >>> f.shape, bool(np.array_equal(f[:14], orbit.x_star[14:]))   # qdot = qd
        ((28,), True)
        """
        return self._compiled("fcl", i, FLOW_OUTPUTS["f_cl"])

    def rhs_casadi(self, i):
        """``f_cl,i`` as a CasADi function of ``(x, xi, p)``, ``p`` one piece (the values of
        ``pieces[i]``), to call inside another CasADi function, and the libraries to link it with.

        Where :meth:`rhs` is compiled, this is its library as an external function: C generated
        for a function that calls it declares it and links to that library, so the closed loop is
        compiled once however many integrators call it. Otherwise it is the SX function.

        Parameters
        ----------
        i : int
            Phase.

        Returns
        -------
        f : casadi.Function
            ``(x, xi, p) -> f_cl,i``.
        links : tuple of Path
            The shared libraries that C calling ``f`` must link (empty for the SX function).

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> f, links = orbit.closed_loop.rhs_casadi(2)
        >>> p = orbit.closed_loop.pieces[2].values_at(orbit.x_star)
        >>> (ref,) = orbit.closed_loop.rhs(2)(orbit.x_star, xi0())
        >>> bool(np.array_equal(f(orbit.x_star, xi0(), p).full().ravel(), ref))
        True
        """
        compiled = self.rhs(i).function
        whole, links = compiled.fn, ()
        if compiled.compiled:
            whole, links = ca.external(compiled.name, str(compiled.library)), (compiled.library,)
        args = [ca.MX.sym(whole.name_in(k), whole.sparsity_in(k)) for k in range(whole.n_in())]
        # the flow alone: C calling it asks the library for its first output only
        return ca.Function(f"{compiled.name}_flow", args, [whole(*args)[0]]), links

    def rhs_jacobian(self, i):
        """Compiled ``(x, xi) -> (f_cl,i, d f_cl,i / dx)``.

        Parameters
        ----------
        i : int
            Phase.

        Returns
        -------
        PieceFunction
            Called as ``fn(x, xi)``, it returns ``(f (28,), df/dx (28, 28))`` by AD.

        Examples
        --------
        Skipped: the first call on a machine compiles the AD Jacobian's C code (about two
        minutes; later calls load it from the cache).

        >>> from walkbmi.control import xi0
        >>> f, J = orbit.closed_loop.rhs_jacobian(1)(orbit.x_star, xi0())  # doctest: +SKIP
        >>> J.shape, bool(np.array_equal(J[:14, 14:], np.eye(14)))         # doctest: +SKIP
        ((28, 28), True)
        """
        return self._compiled("fclJ", i)

    def control_and_outputs(self, i):
        """Compiled ``(x, xi) -> (u, decoupling matrix, y, ydot)``.

        Parameters
        ----------
        i : int
            Phase.

        Returns
        -------
        PieceFunction
            Called as ``fn(x, xi)``, it returns ``Gamma_i`` (8,), ``L_g L_f y`` (8x8; 7x7 in
            phase 2), the outputs ``y`` and their rates ``ydot``.

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> u, A, y, yd = orbit.closed_loop.control_and_outputs(2)(orbit.x_star, xi0())
        >>> u.shape, A.shape, y.shape
        ((8,), (7, 7), (7,))
        """
        return self._compiled("fcl", i, FLOW_OUTPUTS["control_and_outputs"])

    def control_and_forces(self, i):
        """Compiled ``(x, xi) -> (u, lam)``: ``Gamma_i`` and the contact forces under it (the
        same compiled function as :meth:`control_and_outputs`).

        Parameters
        ----------
        i : int
            Phase.

        Returns
        -------
        PieceFunction
            Called as ``fn(x, xi)``, it returns ``Gamma_i`` (8,) and the stance contact forces
            ``lam`` of the domain's constrained dynamics (4) with that input.

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> u, lam = orbit.closed_loop.control_and_forces(1)(orbit.x_star, xi0())
        >>> dom = orbit.closed_loop.hybrid.domains[1]
        >>> _, ref = dom.dynamics(orbit.x_star[:14], orbit.x_star[14:], u)
        >>> bool(np.allclose(lam, ref, rtol=1e-10, atol=1e-8))
        True
        """
        return self._compiled("fcl", i, FLOW_OUTPUTS["control_and_forces"])

    def control(self, i, x, xi):
        """``Gamma_i(x, xi)``; raises :class:`SingularDecouplingError` if L_g L_f y is singular.

        Parameters
        ----------
        i : int
            Phase.
        x : array_like (28,)
        xi : array_like (275,)
            Controller parameters.

        Returns
        -------
        numpy.ndarray (8,)
            The joint torques.

        Raises
        ------
        SingularDecouplingError
            If the decoupling matrix is (numerically) singular at ``x``.

        Examples
        --------
        On the orbit Gamma_i does not depend on xi (Assumption 3):

        >>> from walkbmi.control import xi0
        >>> cl, x = orbit.closed_loop, orbit.x_star
        >>> u0 = cl.control(1, x, xi0())
        >>> u1 = cl.control(1, x, xi0() + 0.01)
        >>> bool(np.allclose(u0, u1, rtol=0, atol=1e-6 * np.abs(u0).max()))
        True
        """
        u, A, _, _ = self.control_and_outputs(i)(x, xi)
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] <= 1e-10 * max(s[0], 1.0):
            raise SingularDecouplingError(
                f"phase {i}: decoupling matrix L_g L_f y_{i} is singular (sigma_min "
                f"{s[-1]:.2e}, sigma_max {s[0]:.2e}); choose other outputs H_{i}")
        return u

    def controller(self, xi):
        """``controller(phase, t, x) -> u`` for :meth:`HybridModel.simulate`.

        Parameters
        ----------
        xi : array_like (275,)
            Controller parameters (checked once, here).

        Returns
        -------
        callable
            ``controller(phase, t, x)`` = ``self.control(phase, x, xi)`` (no time dependence).

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> ctl = orbit.closed_loop.controller(xi0())
        >>> ctl(1, 0.0, orbit.x_star).shape
        (8,)
        """
        xi = check_xi(xi)
        return lambda phase, t, x: self.control(phase, x, xi)
