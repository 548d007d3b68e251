"""Desired evolution q_d,i(theta), the nominal ankle torque u_A*(theta_2) and x_d,2(theta_2).

Built from samples of the exact orbit: each phase is cut at the collocation's interval
boundaries (where the nominal inputs have kinks; inside an interval the orbit is smooth) and on
every piece each coordinate is fitted by a Chebyshev series in theta by least squares on
oversampled Chebyshev points: on the samples the fit error is about 1e-12, and along the whole
closed-loop orbit max |q - q_d(theta)| is about 2e-9 (largest in phase 1); the theta-derivatives
are accurate too. Evaluation works on numpy scalars and on CasADi
symbols (piece selection by ``if_else``), so the controllers are exact SX expressions.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from walkbmi.coordinates import N_Q

DEGREE = 11


@dataclass
class PiecewiseChebyshev:
    """Piecewise Chebyshev series f(theta) (vector-valued) on breakpoints ``breaks``."""

    breaks: np.ndarray  # (P + 1,)
    coefs: np.ndarray  # (P, degree + 1, dim)

    @property
    def dim(self):
        return self.coefs.shape[2]

    def _piece_eval(self, k, th, order):
        a, b = self.breaks[k], self.breaks[k + 1]
        s = (2 * th - (a + b)) / (b - a)
        c = self.coefs[k]
        scale = (2 / (b - a)) ** order
        out = []
        for j in range(self.dim):
            cj = np.polynomial.chebyshev.chebder(c[:, j], order) if order else c[:, j]
            out.append(_clenshaw(cj, s) * scale)
        return out

    def __call__(self, th, order: int = 0):
        """Value (or theta-derivative of ``order``) at ``th``: numpy array or CasADi column."""
        symbolic = isinstance(th, (ca.SX, ca.MX))
        if not symbolic:
            k = int(np.clip(np.searchsorted(self.breaks, th) - 1, 0, len(self.breaks) - 2))
            a, b = self.breaks[k], self.breaks[k + 1]
            c = self.coefs[k]
            if order:
                c = np.polynomial.chebyshev.chebder(c, order, axis=0)
            s = (2 * th - (a + b)) / (b - a)
            return np.polynomial.chebyshev.chebval(s, c) * (2 / (b - a)) ** order
        # outside the breakpoints the end pieces extrapolate smoothly
        result = ca.vertcat(*self._piece_eval(len(self.breaks) - 2, th, order))
        for k in range(len(self.breaks) - 3, -1, -1):
            result = ca.if_else(th < self.breaks[k + 1],
                                ca.vertcat(*self._piece_eval(k, th, order)), result)
        return result


def _clenshaw(c, s):
    b1 = b2 = 0 * s
    for ck in c[:0:-1]:
        b1, b2 = 2 * s * b1 - b2 + ck, b1
    return s * b1 - b2 + c[0]


def fit_piecewise(theta_samples, values, breaks, degree: int = DEGREE) -> PiecewiseChebyshev:
    """Least-squares Chebyshev fit of ``values`` (N, dim) sampled at ``theta_samples`` per piece."""
    theta_samples = np.asarray(theta_samples)
    values = np.asarray(values)
    coefs = []
    for k in range(len(breaks) - 1):
        a, b = breaks[k], breaks[k + 1]
        sel = (theta_samples >= a - 1e-15) & (theta_samples <= b + 1e-15)
        s = (2 * theta_samples[sel] - (a + b)) / (b - a)
        V = np.polynomial.chebyshev.chebvander(s, degree)
        c, *_ = np.linalg.lstsq(V, values[sel], rcond=None)
        coefs.append(c)
    return PiecewiseChebyshev(np.asarray(breaks, dtype=float), np.array(coefs))


@dataclass
class DesiredEvolution:
    """Per phase: ``q_d`` (14-vector of theta), ``theta_rate`` (theta-dot on the orbit as a
    function of theta) and, for phase 2, ``u_ankle`` = u_A*(theta_2)."""

    q_d: dict  # phase -> PiecewiseChebyshev (dim 14)
    theta_rate: dict  # phase -> PiecewiseChebyshev (dim 1)
    u_ankle: PiecewiseChebyshev  # phase 2 stance ankle torque (dim 1)

    def x_d(self, phase, th):
        """Desired state ``(q_d(theta), q_d'(theta) theta_dot*(theta))`` on the orbit."""
        qd = self.q_d[phase](th, 1)
        rate = self.theta_rate[phase](th)
        if isinstance(th, (ca.SX, ca.MX)):
            return ca.vertcat(self.q_d[phase](th), qd * rate[0])
        return np.concatenate([self.q_d[phase](th), qd * rate[0]])

    def to_arrays(self) -> dict:
        out = {}
        for i in (1, 2, 3):
            out[f"qd_breaks_{i}"], out[f"qd_coefs_{i}"] = self.q_d[i].breaks, self.q_d[i].coefs
            out[f"rate_coefs_{i}"] = self.theta_rate[i].coefs
        out["uA_coefs"] = self.u_ankle.coefs
        return out

    @classmethod
    def from_arrays(cls, arr) -> "DesiredEvolution":
        q_d, rate = {}, {}
        for i in (1, 2, 3):
            b = np.asarray(arr[f"qd_breaks_{i}"])
            q_d[i] = PiecewiseChebyshev(b, np.asarray(arr[f"qd_coefs_{i}"]))
            rate[i] = PiecewiseChebyshev(b, np.asarray(arr[f"rate_coefs_{i}"]))
        return cls(q_d, rate, PiecewiseChebyshev(np.asarray(arr["qd_breaks_2"]),
                                                 np.asarray(arr["uA_coefs"])))


def fit_desired(samples: dict, breaks: dict, ankle_index: int) -> DesiredEvolution:
    """Fit from orbit samples: phase -> dict(theta, q (N,14), theta_rate (N,), u (N,8))."""
    q_d, rate = {}, {}
    for i in (1, 2, 3):
        s = samples[i]
        q_d[i] = fit_piecewise(s["theta"], s["q"], breaks[i])
        rate[i] = fit_piecewise(s["theta"], s["theta_rate"][:, None], breaks[i])
    s = samples[2]
    uA = fit_piecewise(s["theta"], s["u"][:, ankle_index:ankle_index + 1], breaks[2])
    assert q_d[1].dim == N_Q
    return DesiredEvolution(q_d, rate, uA)
