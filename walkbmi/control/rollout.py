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
integration error; :func:`walkbmi.validation` measures it.
"""
from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction
from walkbmi.control.params import check_xi
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.coordinates import IDX, N_Q
from walkbmi.hybrid import guards as G
from walkbmi.hybrid.admissibility import check_segment, merge_extremes
from walkbmi.hybrid.simulator import Segment, Trajectory


def heel_lift_threshold(hybrid) -> float:
    """The heel-lift guard's theta threshold (the guard is ``theta(x) - threshold``)."""
    x = np.zeros(2 * N_Q)
    return float(G.hip_ahead_of_heel(hybrid.model, x) - hybrid.guards[2].value(x))


def guard_sx(model, hybrid, i, x):
    """The value of phase ``i``'s guard as SX (the same surfaces as :mod:`walkbmi.hybrid.guards`)."""
    q = x[:N_Q]
    point = {name: ca.Function(name, [model.q_sx], [model.sx(f"p_{name}")])(q)
             for name in ("st_h", "st_rt", "st_lt", "sw_h")}
    if i == 1:
        return 0.5 * (point["st_rt"][2] + point["st_lt"][2])
    if i == 2:
        return q[IDX["y"]] - point["st_h"][1] - heel_lift_threshold(hybrid)
    return point["sw_h"][2]


def fall_margins_sx(model, hybrid, i, x, penetration_tol=1e-4):
    """The fall events of :func:`walkbmi.hybrid.guards.fall_events` as one SX vector (a fall
    when any entry is negative)."""
    q = x[:N_Q]
    out = [q[IDX["z"]] - hybrid.fall_height]
    if i == 3:
        out.append(ca.Function("h", [model.q_sx], [model.sx("p_st_h")])(q)[2] + penetration_tol)
    for k in ("h", "rt", "lt"):
        if i == 3 and k == "h":
            continue
        p = ca.Function(k, [model.q_sx], [model.sx(f"p_sw_{k}")])(q)
        out.append(p[2] + penetration_tol)
    return ca.vertcat(*out)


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
            f = ca.Function(f"f{i}", [cl.x_sx, cl.xi_sx], [cl.sx_closed_loop(i)])
            k1 = f(x, xi)
            k2 = f(x + h / 2 * k1, xi)
            k3 = f(x + h / 2 * k2, xi)
            k4 = f(x + h * k3, xi)
            xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            xs = cl.x_sx
            aux = ca.Function(f"aux{i}", [xs], [guard_sx(m, self.hybrid, i, xs),
                                                fall_margins_sx(m, self.hybrid, i, xs)])
            g, falls = aux(xn)
            fn = ca.Function(f"rk4_{i}_{m.hash}_{cl._fingerprint}", [x, xi, h],
                             [xn, g, falls])
            out[i] = CompiledFunction(fn, compile=m._compile)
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

    def _phase(self, i, step_index, t0, x, xi, max_time, tol=1e-13):
        """Integrate phase i from x; returns (segment, end state, status, reason)."""
        step = self._steppers[i]
        direction = self.hybrid.guards[i].direction
        breaks = self._theta_breaks(i)
        ts, xs = [0.0], [x.copy()]
        t, n = 0.0, 0
        g_prev = float(np.asarray(self.hybrid.guards[i].value(x)).item())
        status, reason = "guard", ""
        if np.min(step(x, xi, 0.0)[2]) < 0:  # a phase that starts below a fall margin (the
            # zero crossing alone would miss it), as in HybridModel.simulate
            seg = Segment(i, step_index, t0 + np.array(ts), np.array(xs), None, None)
            return seg, x.copy(), "fell", self._fall_reason(i, x) + " (at the phase start)"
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
        return seg, np.array(xs[-1]), status, reason

    def _fall_reason(self, i, x):
        for name, fn in G.fall_events(self.model, i, self.hybrid.fall_height):
            if fn(x) < 0:
                return name
        return "fall margin negative"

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
                 progress: bool = False) -> Trajectory:
        """Walk ``n_steps`` steps from ``x0`` (a state of ``start_phase``).

        ``on_section(step, x)`` is called with each pre-toe-strike state (the Poincare section
        S_{1->2}). A fall or a missed guard ends the run with ``status`` and ``reason`` set:
        a reported result, not an exception.
        """
        xi = check_xi(xi)
        x = np.asarray(x0, dtype=float).copy()
        self.hybrid.domains[start_phase].check_state(x)
        traj = Trajectory()
        t0, phase, step = 0.0, start_phase, 0
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=n_steps, desc="simulate", unit="step")
        while step < n_steps:
            seg, x_minus, status, reason = self._phase(phase, step, t0, x, xi, max_phase_time)
            if check_admissibility:
                self._inputs_and_forces(seg, xi)
                viol, ext = check_segment(self.model, phase, step, seg.t, seg.x, seg.lam,
                                          self.hybrid.mu)
                traj.violations += viol
                merge_extremes(traj.extremes, ext)
            traj.segments.append(seg)
            if status != "guard":
                traj.status = status
                traj.reason = f"step {step} phase {phase}: {reason} at t = {seg.t[-1]:.4f} s"
                break
            if phase == 1 and on_section is not None:
                on_section(step, x_minus)
            ev, _ = self.hybrid.transition(phase, step, float(seg.t[-1]), x_minus)
            traj.events.append(ev)
            t0 = float(seg.t[-1])
            if phase == 3:
                step += 1
                traj.steps_completed = step
                if bar is not None:
                    bar.update(1)
            phase = self.hybrid.next_phase(phase)
            x = ev.x_plus
        else:
            traj.status = "completed"
        if bar is not None:
            bar.close()
        return traj
