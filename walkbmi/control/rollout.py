"""Fast closed-loop rollouts: a compiled fixed-step integrator of ``x' = f_cl,i(x, xi)`` with exact
guard location, for long validation runs (100 steps in seconds).

:meth:`walkbmi.hybrid.simulator.HybridModel.simulate` (adaptive DOP853, Python feedback) is the
reference simulator; it spends most of its time in Python per right-hand-side call. Here one
compiled call advances one classical Runge-Kutta (RK4) step of the closed loop *and* evaluates
the phase's guard and its fall margins at the new state, so the Python loop runs once per step
of ``h`` (default 1 ms). The step ``h`` is shortened to land exactly on

* the phase's guard (found by the Illinois variant of regula falsi on the step length, to
  ``1e-13`` in the guard value), and
* the breakpoints of the desired evolution in ``theta`` (the nominal inputs have kinks there; a
  Runge-Kutta step across a kink loses its order), found the same way.

So the rollout is a 4th-order one-step method on smooth pieces, with transitions at the guards
as in the hybrid model. The fixed point of this discrete map differs from the orbit's by the
integration error; :func:`walkbmi.validation.validate` measures it.
"""
from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction
from walkbmi.control.params import check_xi
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.coordinates import N_Q
from walkbmi.hybrid.cycle import Segment, Trajectory, walk
from walkbmi.hybrid.guards import ON_GUARD_TOL


class Rollout:
    """Fixed-step closed-loop simulation of the walking cycle under ``Gamma_i(x, xi)``.

    Parameters
    ----------
    closed_loop : walkbmi.control.virtual.ClosedLoop
    h : float
        Nominal step length (s).
    samples_every : int
        Keep every ``samples_every``-th state (and the phase ends) in the returned segments;
        the admissibility check and the plots use these samples.

    Examples
    --------
    >>> from walkbmi.control.rollout import Rollout
    >>> rollout = Rollout(orbit.closed_loop, h=2e-3)
    >>> rollout.h, rollout.samples_every
    (0.002, 5)
    """

    def __init__(self, closed_loop, h: float = 1e-3, samples_every: int = 5):
        self.cl = closed_loop
        self.hybrid = closed_loop.hybrid
        self.model = closed_loop.model
        self.h = float(h)
        self.samples_every = int(samples_every)

    @cached_property
    def _steppers(self):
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

    def _shorten(self, step, x, xi, h, fn, tol):
        """The step length s in (0, h] with ``fn(step(x, s)) = 0`` (Illinois regula falsi);
        ``fn(x) > 0`` is assumed, ``fn(step(x, h)) <= 0`` given."""
        a, fa = 0.0, fn(x, None)
        b = h
        xb = step(x, xi, b)
        fb = fn(xb[0], xb)
        side = 0
        for _ in range(60):
            s = (a * fb - b * fa) / (fb - fa)
            xs = step(x, xi, s)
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

    def _phase(self, i, step_index, t0, x, xi, max_time, tol=1e-13, guard_offset=0.0,
               fall_offsets=None, t_stop=None):
        """Integrate phase i from x; returns (segment, status, reason) (see
        :mod:`walkbmi.hybrid.cycle` for the offsets and ``t_stop``)."""
        compiled = self._steppers[i]
        off = 0.0 if fall_offsets is None else np.asarray(fall_offsets, dtype=float)

        def step(y, p, s):
            xn, g, falls = compiled(y, p, s)
            return xn, g - guard_offset, np.asarray(falls).ravel() - off

        direction = self.hybrid.guards[i].direction
        breaks = self._theta_breaks(i)
        ts, xs = [0.0], [x.copy()]
        t, n = 0.0, 0
        g_prev = self.hybrid.guards[i].value(x) - guard_offset
        status, reason = "guard", ""
        low = np.flatnonzero(self.hybrid.fall_margins[i].values(x) - off < 0)
        fallen = self.hybrid.fall_margins[i].names[low[0]] if low.size else None
        if fallen is not None:  # a phase that starts below a fall margin (the zero crossing
            # alone would miss it), as in HybridModel.simulate
            seg = Segment(i, step_index, t0 + np.array(ts), np.array(xs), None, None)
            return seg, "fell", f"{fallen} (at the start of the phase)"
        if abs(g_prev) <= ON_GUARD_TOL:  # starts on its guard (the section state x*), as in
            # HybridModel.simulate: its sign is round-off, and either sign must end the phase
            return Segment(i, step_index, t0 + np.array(ts), np.array(xs), None, None), \
                "guard", ""
        while True:
            out = step(x, xi, self.h)
            xn, g, falls = out
            th, thn = x[THETA_INDEX], xn[THETA_INDEX]
            crossed = [b for b in breaks if th < b <= thn]
            if crossed:  # land on the first breakpoint in theta
                b = crossed[0]
                s, out = self._shorten(step, x, xi, self.h,
                                       lambda y, _o, b=b: b - y[THETA_INDEX], 1e-14)
                xn, g, falls = out
            else:
                s = self.h
            stop = t_stop is not None and t + s >= t_stop
            if stop:  # land on the push's instant
                s = t_stop - t
                out = step(x, xi, s)
                xn, g, falls = out
            if direction * g.item() >= 0 and direction * g_prev < 0:  # guard crossed
                s, out = self._shorten(step, x, xi, s,
                                       lambda y, o: -direction * float(
                                           o[1].item() if o is not None else g_prev), tol)
                xn, g, falls = out
                t += s
                ts.append(t)
                xs.append(np.array(xn))
                break
            t += s
            n += 1
            x, g_prev = np.array(xn), g.item()
            if stop and np.min(falls) >= 0:
                status = "stop"
                ts.append(t_stop)
                xs.append(x.copy())
                break
            if np.min(falls) < 0:
                status = "fell"
                reason = self.hybrid.fall_margins[i].names[int(np.argmin(falls))]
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

    def _fall_reason(self, i, x):
        return self.hybrid.fall_margins[i].first_negative(x) or "fall margin negative"

    def _inputs_and_forces(self, seg, xi):
        """Inputs Gamma_i and contact forces at a segment's samples (for admissibility)."""
        dom = self.hybrid.domains[seg.phase]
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
        Two steps from the orbit's fixed point come back to it on the section (to the RK4
        error with ``h`` = 1 ms):

        >>> from walkbmi.control import xi0
        >>> from walkbmi.control.rollout import Rollout
        >>> on_section = []
        >>> traj = Rollout(orbit.closed_loop).simulate(
        ...     orbit.x_star, xi0(), n_steps=2, check_admissibility=False,
        ...     on_section=lambda step, x: on_section.append(x))
        >>> traj.status, traj.steps_completed, len(on_section)
        ('completed', 2, 2)
        >>> bool(np.max(np.abs(on_section[1] - orbit.x_star)) < 1e-4)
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
