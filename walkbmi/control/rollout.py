"""Fast closed-loop rollouts: a compiled 8th-order fixed-step integrator of ``x' = f_cl,i(x, xi)``
with exact event location, for long validation runs and robustness studies.

:meth:`walkbmi.hybrid.simulator.HybridModel.simulate` (adaptive DOP853, Python feedback) is the
reference simulator; it spends most of its time in Python per right-hand-side call. Here one
compiled call advances one step of Cooper and Verner's 8th-order, 11-stage explicit Runge-Kutta
method (positive weights, so the round-off of the closed loop is not amplified) *and* evaluates
the phase's guard, its rate and the fall margins at the new state; the Python loop runs once per
step of ``h`` (default 10 ms: a fixed-point error floor of about 1.5e-9 on the Poincare section,
against 6e-9 for RK4 at 1 ms, for 11 evaluations of the closed loop per 10 ms instead of 40).
Each step is on one piece of the desired evolution: the compiled closed loop takes that piece's
Chebyshev coefficients as an input instead of choosing the piece by ``if_else`` on ``theta``, so
no stage of a step evaluates the next piece (a kink inside the step would cost the method its
order: with the ``if_else`` closed loop the error stalls near 1e-10 per phase). A step ends
exactly on

* a breakpoint of the desired evolution in ``theta`` (the nominal inputs have kinks there),
* the phase's guard (to ``1e-13`` in the guard value), and
* a requested stop time (``t_stop``, for an impulsive push),

by Henon's trick: the last step takes the event's own function as the independent variable
(``dx/ds = f / (ds/dt)``, with ``s = theta`` or the guard value; the time is integrated
alongside), so it lands on the event in one step of the same order. When the event's rate is
not safely signed, the step length is found by the Illinois variant of regula falsi instead.

Samples: every step end (at the default ``samples_every = 1``), and, for a step longer than
:data:`SAMPLE_SPACING` (5 ms), its midpoint as well: the state of the method's stage at
``c = 1/2``, free, accurate to about 1e-6 (the step ends to about 1e-10), so the admissibility
checks see a state about every 5 ms as before.

``method="rk4"`` keeps the previous integrator (classical RK4 at ``h`` = 1 ms, regula falsi onto
the guards and breakpoints), for the benchmark.
"""
from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction, compile_all
from walkbmi.control.params import check_xi
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.coordinates import N_Q
from walkbmi.hybrid.cycle import Segment, Trajectory, walk
from walkbmi.hybrid.guards import ON_GUARD_TOL

#: the kept samples' spacing (s) by default, as the RK4 rollout's (every 5th step of 1 ms)
SAMPLE_SPACING = 5e-3

#: default step (s) of each method
DEFAULT_H = {"rk8": 1e-2, "rk4": 1e-3}

_THD = N_Q + THETA_INDEX

#: the stage of Cooper-Verner's method at c = 1/2 whose state is 5th-order accurate there: the
#: midpoint sample of a step longer than SAMPLE_SPACING
_MID_STAGE = 8


def _cooper_verner():
    """Butcher tableau (A, b) of Cooper & Verner's 8th-order 11-stage method (SIAM J. Numer.
    Anal. 9, 1972); weights 1/20, 49/180, 16/45, 49/180, 1/20 on the Lobatto-like nodes."""
    s = np.sqrt(21.0)
    A = np.zeros((11, 11))
    A[1, 0] = 1 / 2
    A[2, :2] = [1 / 4, 1 / 4]
    A[3, :3] = [1 / 7, (-7 - 3 * s) / 98, (21 + 5 * s) / 49]
    A[4, :4] = [(11 + s) / 84, 0, (18 + 4 * s) / 63, (21 - s) / 252]
    A[5, :5] = [(5 + s) / 48, 0, (9 + s) / 36, (-231 + 14 * s) / 360, (63 - 7 * s) / 80]
    A[6, :6] = [(10 - s) / 42, 0, (-432 + 92 * s) / 315, (633 - 145 * s) / 90,
                (-504 + 115 * s) / 70, (63 - 13 * s) / 35]
    A[7, :7] = [1 / 14, 0, 0, 0, (14 - 3 * s) / 126, (13 - 3 * s) / 63, 1 / 9]
    A[8, :8] = [1 / 32, 0, 0, 0, (91 - 21 * s) / 576, 11 / 72, (-385 - 75 * s) / 1152,
                (63 + 13 * s) / 128]
    A[9, :9] = [1 / 14, 0, 0, 0, 1 / 9, (-733 - 147 * s) / 2205, (515 + 111 * s) / 504,
                (-51 - 11 * s) / 56, (132 + 28 * s) / 245]
    A[10, :10] = [0, 0, 0, 0, (-42 + 7 * s) / 18, (-18 + 28 * s) / 45, (-273 - 53 * s) / 72,
                  (301 + 53 * s) / 72, (28 - 28 * s) / 45, (49 - 7 * s) / 18]
    b = np.array([1 / 20, 0, 0, 0, 0, 0, 0, 49 / 180, 16 / 45, 49 / 180, 1 / 20])
    return A, b


class Rollout:
    """Fixed-step closed-loop simulation of the walking cycle under ``Gamma_i(x, xi)``.

    Parameters
    ----------
    closed_loop : walkbmi.control.virtual.ClosedLoop
    h : float, optional
        The integrator's step (s): the longest step, shortened onto the events. Default 10 ms
        for ``"rk8"`` (1 ms for ``"rk4"``, whose step it always was).
    samples_every : int, optional
        Keep every ``samples_every``-th step's end state (and the phase ends) in the returned
        segments; the admissibility check and the plots use these samples. With 1, a step
        longer than :data:`SAMPLE_SPACING` also gives its midpoint (see the module doc).
        Default: the integer nearest to ``SAMPLE_SPACING / h``, at least 1 (samples about
        every 5 ms for any ``h``).
    method : {"rk8", "rk4"}
        Cooper-Verner 8th order with Henon event location (default), or the previous classical
        RK4 with regula falsi (kept for the benchmark; no ``guard_offset``/``fall_offsets``/
        ``t_stop``).

    Examples
    --------
    >>> from walkbmi.control.rollout import Rollout
    >>> rollout = Rollout(orbit.closed_loop)
    >>> rollout.method, rollout.h, rollout.samples_every
    ('rk8', 0.01, 1)
    >>> Rollout(orbit.closed_loop, h=1e-3, method="rk4").samples_every
    5
    """

    def __init__(self, closed_loop, h: float | None = None, samples_every: int | None = None,
                 method: str = "rk8"):
        if method not in DEFAULT_H:
            raise ValueError(f"method must be one of {sorted(DEFAULT_H)}, got {method!r}")
        self.cl = closed_loop
        self.hybrid = closed_loop.hybrid
        self.model = closed_loop.model
        self.method = method
        self.h = float(DEFAULT_H[method] if h is None else h)
        if not self.h > 0:
            raise ValueError(f"h must be positive, got {h!r}")
        self.samples_every = int(samples_every) if samples_every is not None else \
            max(1, round(SAMPLE_SPACING / self.h))

    # -- compiled steppers -----------------------------------------------------------------------
    @cached_property
    def _steppers(self):
        return self._rk8_steppers if self.method == "rk8" else self._rk4_steppers

    @cached_property
    def _rk8_steppers(self):
        """Per phase: ``(x, xi, p, h, w) -> (x_new, dt, s, gdot, falls, x_mid, dt_mid)``: one
        step of length ``h`` in ``s`` with ``ds/dt = w0 + w1 thetadot + w2 gdot`` (time, theta
        or the guard as the independent variable), on the piece ``p`` of the desired
        evolution; ``s`` is the guard's surface at ``x_new`` (its threshold not subtracted),
        ``x_mid`` the state at ``s + h/2``, ``dt_mid`` its time from the start."""
        cl, m = self.cl, self.model
        A, b = _cooper_verner()
        out, links = {}, set()
        for i in (1, 2, 3):
            f, linked = cl.rhs_casadi(i)  # compiled once, called by the stepper's C
            links.update(linked)
            guard = self.hybrid.guards[i]
            gdot = ca.Function("gdot", [cl.x_sx],
                               [ca.jtimes(guard.surface, m.q_sx, m.qd_sx)])
            x = ca.MX.sym("x", 2 * N_Q)
            xi = ca.MX.sym("xi", cl.xi_sx.shape[0])
            p = ca.MX.sym("p", f.size1_in(2))
            h = ca.MX.sym("h")
            w = ca.MX.sym("w", 3)
            ks, ts, mid = [], [], None
            for j in range(len(b)):
                y, tj = x, 0
                for l in range(j):
                    if A[j, l] != 0:
                        y = y + (h * A[j, l]) * ks[l]
                        tj = tj + (h * A[j, l]) * ts[l]
                if j == _MID_STAGE:
                    mid = (y, tj)
                rate = w[0] + w[1] * y[_THD] + w[2] * gdot(y)
                ks.append(f(y, xi, p) / rate)
                ts.append(1 / rate)
            xn = x + h * sum(bj * k for bj, k in zip(b, ks) if bj)
            dt = h * sum(bj * t for bj, t in zip(b, ts) if bj)
            # on one piece, and the guard's surface without its threshold (heel lift: the
            # gait's theta, which _Phase subtracts): every fit and gait of that degree and
            # dimension shares the C code
            out[i] = ca.Function(f"rk8_{i}_{m.hash}_{cl.piece_hash}", [x, xi, p, h, w],
                                 [xn, dt, guard.measure_sx(xn), gdot(xn),
                                  self.hybrid.fall_margins[i].sx(xn), mid[0], mid[1]])
        return dict(zip(out, compile_all(out.values(), compile=m._compile,
                                         links=sorted(links))))  # in parallel

    @cached_property
    def _rk4_steppers(self):
        cl, m = self.cl, self.model
        out = {}
        for i in (1, 2, 3):
            x = ca.MX.sym("x", 2 * N_Q)
            xi = ca.MX.sym("xi", cl.xi_sx.shape[0])
            h = ca.MX.sym("h")
            p = ca.MX.sym("p", cl.p_sx.shape[0])  # the desired evolution: an input, so the
            # stepper compiles once per model and structure (cl.structure_hash), not per fit
            f = ca.Function(f"f{i}", [cl.x_sx, cl.xi_sx, cl.p_sx], [cl.sx_closed_loop(i)])
            k1 = f(x, xi, p)
            k2 = f(x + h / 2 * k1, xi, p)
            k3 = f(x + h / 2 * k2, xi, p)
            k4 = f(x + h * k3, xi, p)
            xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            g, falls = self.hybrid.guards[i].sx(xn), self.hybrid.fall_margins[i].sx(xn)
            fn = ca.Function(f"rk4_{i}_{m.hash}_{cl.structure_hash}", [x, xi, h, p],
                             [xn, g, falls])
            compiled = CompiledFunction(fn, compile=m._compile)
            out[i] = lambda x, xi, h, compiled=compiled, p=cl.p_value: compiled(x, xi, h, p)
        return out

    def _theta_breaks(self, i):
        return np.asarray(self.cl.desired.q_d[i].breaks[1:-1], dtype=float)

    @staticmethod
    def _shorten(step, x, h, fn, tol):
        """The step length s in (0, h] with ``fn(step(x, s)) = 0`` (Illinois regula falsi);
        ``fn(x) > 0`` is assumed, ``fn(step(x, h)) <= 0`` given."""
        a, fa = 0.0, fn(x, None)
        b = h
        xb = step(x, b)
        fb = fn(xb[0], xb)
        side = 0
        s, xs = b, xb
        for _ in range(60):
            s = (a * fb - b * fa) / (fb - fa)
            xs = step(x, s)
            fs = fn(xs[0], xs)
            if abs(fs) <= tol or b - a < 1e-15:
                return s, xs
            if fs * fb > 0:
                b, fb = s, fs
                if side == -1:
                    fa /= 2
                side = -1
            else:
                a, fa = s, fs
                if side == 1:
                    fb /= 2
                side = 1
        return s, xs

    # -- one phase ---------------------------------------------------------------------------------
    def _phase(self, i, step_index, t0, x, xi, max_time, tol=1e-13, guard_offset: float = 0.0,
               fall_offsets=None, t_stop: float | None = None):
        """Integrate phase i from x; returns (segment, status, reason) (see
        :mod:`walkbmi.hybrid.cycle`).

        Parameters
        ----------
        i, step_index : int
            The phase and the step.
        t0 : float
            Global time at the start of the phase.
        x : numpy.ndarray (28,)
        xi : numpy.ndarray (275,)
        max_time : float
            Phase time after which the phase is a missed guard.
        tol : float
            Guard value at the located crossing.
        guard_offset : float
            The guard is crossed where ``guards[i].value(x) - guard_offset`` changes sign (the
            ground under the next heel at another height).
        fall_offsets : numpy.ndarray, optional
            Subtracted from the fall margins ``hybrid.fall_margins[i].values(x)`` before the
            fall test.
        t_stop : float, optional
            Phase time (s since the phase began) at which to stop, landing on it: status
            ``"stop"``, the segment ending there. A guard crossing or a fall before wins.

        Returns
        -------
        segment : Segment
        status : str
            ``"guard"``, ``"fell"``, ``"missed guard"`` or ``"stop"``.
        reason : str
        """
        offsets = np.zeros(len(self.hybrid.fall_margins[i].names)) if fall_offsets is None \
            else np.asarray(fall_offsets, dtype=float)
        if self.method == "rk4":
            if guard_offset or fall_offsets is not None or t_stop is not None:
                raise ValueError("guard_offset, fall_offsets and t_stop need method='rk8'")
            return self._phase_rk4(i, step_index, t0, x, xi, max_time, tol)
        return _Phase(self, i, xi, max_time, tol, float(guard_offset), offsets,
                      t_stop).run(step_index, t0, x)

    def _phase_rk4(self, i, step_index, t0, x, xi, max_time, tol=1e-13):
        """The previous integrator: RK4 steps of ``h``, regula falsi onto guards and breaks."""
        stepper = self._steppers[i]

        def step(y, s):
            return stepper(y, xi, s)

        direction = self.hybrid.guards[i].direction
        breaks = self._theta_breaks(i)
        ts, xs = [0.0], [x.copy()]
        t, n = 0.0, 0
        g_prev = self.hybrid.guards[i].value(x)
        status, reason = "guard", ""
        fallen = self.hybrid.fall_margins[i].first_negative(x)
        if fallen is not None:  # a phase that starts below a fall margin (the zero crossing
            # alone would miss it), as in HybridModel.simulate
            seg = Segment(i, step_index, t0 + np.array(ts), np.array(xs), None, None)
            return seg, "fell", f"{fallen} (at the start of the phase)"
        if abs(g_prev) <= ON_GUARD_TOL:  # starts on its guard (the section state x*)
            return Segment(i, step_index, t0 + np.array(ts), np.array(xs), None, None), \
                "guard", ""
        while True:
            out = step(x, self.h)
            xn, g, falls = out
            th, thn = x[THETA_INDEX], xn[THETA_INDEX]
            crossed = [b for b in breaks if th < b <= thn]
            if crossed:  # land on the first breakpoint in theta
                b = crossed[0]
                s, out = self._shorten(step, x, self.h,
                                       lambda y, _o, b=b: b - y[THETA_INDEX], 1e-14)
                xn, g, falls = out
            else:
                s = self.h
            if direction * g.item() >= 0 and direction * g_prev < 0:  # guard crossed
                s, out = self._shorten(step, x, s,
                                       lambda y, o, g_prev=g_prev: -direction * float(
                                           o[1].item() if o is not None else g_prev), tol)
                xn, g, falls = out
                t += s
                ts.append(t)
                xs.append(np.array(xn))
                break
            t += s
            n += 1
            x, g_prev = np.array(xn), g.item()
            if np.min(falls) < 0:
                status = "fell"
                reason = self._fall_reason(i, x)
                ts.append(t)
                xs.append(x.copy())
                break
            if not np.all(np.isfinite(x)):
                status, reason = "fell", "state became non-finite"
                break
            if n % self.samples_every == 0:
                ts.append(t)
                xs.append(x.copy())
            if t > max_time:
                status = "missed guard"
                reason = f"no {self.hybrid.guards[i].name} within {max_time} s"
                break
        seg = Segment(i, step_index, t0 + np.array(ts), np.array(xs), None, None)
        return seg, status, reason

    def _fall_reason(self, i, x, offsets=None):
        fm = self.hybrid.fall_margins[i]
        if offsets is None:
            return fm.first_negative(x) or "fall margin negative"
        bad = np.flatnonzero(fm.values(x) - offsets < 0)
        return fm.names[bad[0]] if bad.size else "fall margin negative"

    def _inputs_and_forces(self, seg, xi):
        """Inputs Gamma_i and contact forces at a segment's samples (for admissibility)."""
        if self.method == "rk8":
            fn = self.cl.control_and_forces(seg.phase)
            pairs = [fn(x, xi) for x in seg.x]
            seg.u = np.array([u for u, _ in pairs])
            seg.lam = np.array([lam for _, lam in pairs])
            return
        dom = self.hybrid.domains[seg.phase]  # the previous path (two calls a sample)
        ctl = self.cl.control_and_outputs(seg.phase)
        us, lams = [], []
        for x in seg.x:
            u = np.asarray(ctl(x, xi)[0]).ravel()
            _, lam = dom.dynamics(x[:N_Q], x[N_Q:], u)
            us.append(u)
            lams.append(lam)
        seg.u, seg.lam = np.array(us), np.array(lams)

    def simulate(self, x0, xi, n_steps: int, start_phase: int = 1, max_phase_time: float = 2.0,
                 on_section=None, check_admissibility: bool = True,
                 progress: bool = False, bilateral: bool = False,
                 disturbance=None) -> Trajectory:
        """Walk ``n_steps`` steps from ``x0`` (a state of ``start_phase``).

        Parameters
        ----------
        x0 : array_like (28,)
        xi : array_like (275,)
            Controller parameters.
        n_steps : int
        start_phase : int
        max_phase_time : float
            A phase without its guard crossing within this time is a missed guard.
        on_section : callable, optional
            ``on_section(step, x)`` with each pre-toe-strike state (the Poincare section
            S_{1->2}).
        check_admissibility : bool
            Check the sampled segments and the impacts (:func:`walkbmi.hybrid.cycle.walk`).
        progress : bool
        bilateral : bool
            Carry on past violations (bilateral contacts); by default the first one ends the
            run as ``"inadmissible"``.
        disturbance : walkbmi.hybrid.disturbance.Disturbance, optional
            Uneven ground and pushes (:func:`walkbmi.hybrid.cycle.walk`).

        Returns
        -------
        Trajectory
            A fall, a missed guard or (unilateral) a violation ends the run with ``status``
            and ``reason`` set: a reported result, not an exception.

        Raises
        ------
        walkbmi.control.params.XiError
            For a malformed ``xi``.
        walkbmi.hybrid.domains.PhaseStateError
            For an ``x0`` off the phase's manifold.

        Examples
        --------
        Two steps from the orbit's fixed point come back to it on the section (to the
        integration error, about 1e-9):

        >>> from walkbmi.control import xi0
        >>> from walkbmi.control.rollout import Rollout
        >>> on_section = []
        >>> traj = Rollout(orbit.closed_loop).simulate(
        ...     orbit.x_star, xi0(), n_steps=2, check_admissibility=False,
        ...     on_section=lambda step, x: on_section.append(x))
        >>> traj.status, traj.steps_completed, len(on_section)
        ('completed', 2, 2)
        >>> bool(np.max(np.abs(on_section[1] - orbit.x_star)) < 1e-6)
        True
        """
        xi = check_xi(xi)
        return walk(self.hybrid, x0,
                    lambda i, k, t0, x, **options: self._phase(i, k, t0, x, xi, max_phase_time,
                                                               **options),
                    n_steps, start_phase, on_section=on_section,
                    check_admissibility=check_admissibility,
                    forces=lambda seg: self._inputs_and_forces(seg, xi), progress=progress,
                    bilateral=bilateral, disturbance=disturbance)


#: the events a step can end on: a breakpoint of the desired evolution, the guard, t_stop
_BREAK, _GUARD, _STOP = "break", "guard", "stop"

#: a predicted event this many steps away is reached by one located step
_REACH = 1.25


class _Phase:
    """One phase integrated by :class:`Rollout`'s rk8 steppers: the event bookkeeping."""

    def __init__(self, rollout, i, xi, max_time, tol, guard_offset, fall_offsets, t_stop):
        self.ro, self.i, self.xi = rollout, i, xi
        self.max_time, self.tol = max_time, tol
        self.guard = rollout.hybrid.guards[i]
        self.falls = rollout.hybrid.fall_margins[i]
        self.direction = self.guard.direction
        self.offset, self.fall_offsets, self.t_stop = guard_offset, fall_offsets, t_stop
        self.stepper = rollout._steppers[i]
        self.breaks = np.asarray(rollout.cl.desired.q_d[i].breaks, dtype=float)
        self.piece_values = rollout.cl.pieces[i].values
        self.calls = 0

    # a step from the state (x, g, gd) with the piece k: returns the state record of its end
    def _step(self, x, k, h, w):
        self.calls += 1
        xn, dt, g, gd, falls, xm, tm = self.stepper(x, self.xi, self.piece_values[k], h, w)
        g = float(g[0]) - self.guard.threshold - self.offset  # as guard.value(x) - offset
        return xn, float(dt[0]), g, float(gd[0]), falls, xm, float(tm[0])

    def _time_step(self, x, k, h):
        xn, _, g, gd, falls, xm, _ = self._step(x, k, h, (1.0, 0.0, 0.0))
        return xn, h, g, gd, falls, xm, h / 2

    def _bounds(self, k):
        lo = self.breaks[k] if k > 0 else -np.inf
        hi = self.breaks[k + 1] if k < len(self.breaks) - 2 else np.inf
        return lo, hi

    def _henon_break(self, x, k, level, h_max):
        """One step from x onto theta = level with theta as the independent variable, when
        theta moves towards it; None when it does not or the step fails."""
        th, thd = x[THETA_INDEX], x[_THD]
        if thd * (level - th) > 0:
            out = self._step(x, k, level - th, (0.0, 1.0, 0.0))
            xn, dt = out[:2]
            if np.isfinite(dt) and 0 < dt <= h_max and np.all(np.isfinite(xn)):
                xn[THETA_INDEX] = level  # exact up to round-off already: dtheta/dtheta = 1
                return out
        return None

    def _henon_guard(self, x, g, gd, k, h_max):
        """Steps from x onto the guard (value within tol) with the guard value as the
        independent variable, while it moves towards the guard; None when it does not."""
        if not self.direction * gd > 0:
            return None
        xn, dt, gn, gdn, falls, xm, tm = self._step(x, k, -g, (0.0, 0.0, 1.0))
        for _ in range(3):  # the guard is not linear in x: one more tiny step or two
            if abs(gn) <= self.tol or not self.direction * gdn > 0:
                break
            xn, dt2, gn, gdn, falls, _, _ = self._step(xn, k, -gn, (0.0, 0.0, 1.0))
            dt += dt2
        if abs(gn) <= self.tol and np.isfinite(dt) and 0 < dt <= h_max:
            return xn, dt, gn, gdn, falls, xm, tm
        return None

    def _to_break(self, x, k, level, h):
        """A step from x onto theta = level, crossed within the time step h: Henon, else
        regula falsi on the step length."""
        out = self._henon_break(x, k, level, 2 * h)
        if out is not None:
            return out
        sign = np.sign(level - x[THETA_INDEX])
        s, out = Rollout._shorten(lambda y, s: self._time_step(y, k, s), x, h,
                                  lambda y, _o: sign * (level - y[THETA_INDEX]), 1e-14)
        out = list(out)
        out[0][THETA_INDEX] = level
        out[1] = s
        return tuple(out)

    def _to_guard(self, x, g, gd, k, h):
        """A step from x onto the guard, crossed within the time step h: Henon, else regula
        falsi on the step length."""
        out = self._henon_guard(x, g, gd, k, 2 * h)
        if out is not None:
            return out
        d = self.direction
        s, out = Rollout._shorten(lambda y, s: self._time_step(y, k, s), x, h,
                                  lambda y, o: -d * (o[2] if o is not None else g), self.tol)
        out = list(out)
        out[1] = s
        return tuple(out)

    def run(self, step_index, t0, x):
        i, ro = self.i, self.ro
        ts, xs = [0.0], [x.copy()]

        def segment():
            seg = Segment(i, step_index, t0 + np.array(ts), np.array(xs), None, None)
            seg.rhs_evaluations = 11 * self.calls
            return seg

        if np.any(self.falls.values(x) - self.fall_offsets < 0):  # a phase that starts below a
            # fall margin (the zero crossing alone would miss it), as in HybridModel.simulate
            return segment(), "fell", \
                f"{ro._fall_reason(i, x, self.fall_offsets)} (at the start of the phase)"
        g = self.guard.value(x) - self.offset
        if abs(g) <= ON_GUARD_TOL:  # starts on its guard (the section state x*), as in
            # HybridModel.simulate: its sign is round-off, and either sign must end the phase
            return segment(), "guard", ""
        if self.t_stop is not None and self.t_stop <= 0:
            return segment(), "stop", ""
        gd = float(self.guard.gradient(x)[:N_Q] @ x[N_Q:])
        k = int(np.clip(np.searchsorted(self.breaks, x[THETA_INDEX], side="right") - 1, 0,
                        len(self.breaks) - 2))  # the piece if_else picks in q_d
        t, n, H = 0.0, 0, ro.h
        d = self.direction
        while True:
            th, thd = x[THETA_INDEX], x[_THD]
            lo, hi = self._bounds(k)
            tau_b = (hi - th) / thd if thd > 0 else (lo - th) / thd if thd < 0 else np.inf
            tau_g = -g / gd if d * gd > 0 else np.inf
            tau_s = self.t_stop - t if self.t_stop is not None else np.inf
            h, target, level, out = H, None, None, None
            if tau_s <= min(H, tau_b, tau_g):
                h, target = tau_s, _STOP
            elif tau_g <= min(tau_b, _REACH * H):
                out = self._henon_guard(x, g, gd, k, 2 * _REACH * H)
                target = _GUARD if out is not None else None
            elif tau_b <= _REACH * H:
                level = hi if thd > 0 else lo
                out = self._henon_break(x, k, level, 2 * _REACH * H)
                target = _BREAK if out is not None else None
            elif min(tau_b, tau_g) < 2 * H:
                h = min(tau_b, tau_g) / 2  # two even steps, not a long one and a sliver
            if out is None:
                out = self._time_step(x, k, h)
            # the first event inside the step, if it is not the one the step was aimed at
            for _ in range(4):
                xn, dt = out[:2]
                if not np.all(np.isfinite(xn)):
                    break
                first = self._first_event(x, g, t, out, lo, hi, target)
                if first is None:
                    break
                target, level = first
                if target == _GUARD:
                    out = self._to_guard(x, g, gd, k, dt)
                elif target == _BREAK:
                    out = self._to_break(x, k, level, dt)
                else:
                    out = self._time_step(x, k, self.t_stop - t)
            xn, dt, gn, gdn, falls, xm, tm = out
            if not np.all(np.isfinite(xn)):
                return segment(), "fell", "state became non-finite"
            if ro.samples_every == 1 and dt > SAMPLE_SPACING * (1 + 1e-9) and 0 < tm < dt:
                ts.append(t + tm)  # a long step's midpoint (5th-order accurate) as a sample
                xs.append(np.array(xm))
            t = self.t_stop if target == _STOP else t + dt
            n += 1
            x, g, gd = np.array(xn), gn, gdn
            if target == _BREAK:
                k += 1 if level == hi else -1
            if np.min(falls - self.fall_offsets) < 0:  # before a guard at the same step's end
                ts.append(t)
                xs.append(x.copy())
                return segment(), "fell", ro._fall_reason(i, x, self.fall_offsets)
            if target == _GUARD:
                ts.append(t)
                xs.append(x.copy())
                return segment(), "guard", ""
            if target == _STOP:
                ts.append(t)
                xs.append(x.copy())
                return segment(), "stop", ""
            if n % ro.samples_every == 0:
                ts.append(t)
                xs.append(x.copy())
            if t > self.max_time:
                if ts[-1] != t:
                    ts.append(t)
                    xs.append(x.copy())
                return segment(), "missed guard", \
                    f"no {self.guard.name} within {self.max_time} s"

    def _first_event(self, x, g, t, out, lo, hi, aimed):
        """The earliest event crossed inside the step ``x -> out`` other than where it landed
        (by linear interpolation of the event functions over the step), or None."""
        xn, dt, gn = out[:3]
        th, thn = x[THETA_INDEX], xn[THETA_INDEX]
        found = []
        if aimed != _BREAK or not (thn == hi or thn == lo):
            if thn > hi:
                found.append(((hi - th) / (thn - th), _BREAK, hi))
            elif thn < lo:
                found.append(((lo - th) / (thn - th), _BREAK, lo))
        if aimed != _GUARD and self.direction * gn >= 0 > self.direction * g:
            found.append((g / (g - gn), _GUARD, 0.0))
        if aimed != _STOP and self.t_stop is not None and t + dt > self.t_stop:
            found.append(((self.t_stop - t) / dt, _STOP, None))
        if not found:
            return None
        _, kind, level = min(found, key=lambda e: e[0])
        return kind, level
