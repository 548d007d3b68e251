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
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction
from walkbmi.control.params import ANKLE_INPUT, N_XI, check_xi, unpack
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.coordinates import N_Q, N_U


class SingularDecouplingError(RuntimeError):
    """The decoupling matrix L_g L_f y is singular: the outputs do not have relative degree 2."""


@dataclass(frozen=True)
class GainSettings:
    """Output dynamics ``ydd + K_D/eps ydot + K_P/eps^2 y = 0`` (critically damped default,
    time constant ``eps``)."""

    eps: float = 0.05
    kp: float = 1.0
    kd: float = 2.0


class ClosedLoop:
    """The closed-loop vector fields of the three phases for one orbit's desired evolution.

    Parameters
    ----------
    hybrid : HybridModel
    desired : DesiredEvolution
    gains : GainSettings
    """

    def __init__(self, hybrid, desired, gains: GainSettings = GainSettings()):
        self.hybrid = hybrid
        self.model = hybrid.model
        self.desired = desired
        self.gains = gains
        self.x_sx = ca.vertcat(self.model.q_sx, self.model.qd_sx)
        self.xi_sx = ca.SX.sym("xi", N_XI)

    def _control_sx(self, i):
        m, d = self.model, self.desired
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
        return {i: self._control_sx(i) for i in (1, 2, 3)}

    def sx_closed_loop(self, i):
        """``f_cl,i(x, xi)`` (28) as SX in ``(self.x_sx, self.xi_sx)``."""
        return ca.vertcat(self.model.qd_sx, self._sx[i][4])

    def sx_control(self, i):
        """``Gamma_i(x, xi)`` (8) as SX."""
        return self._sx[i][0]

    def _compiled(self, name, outs_fn):
        cache = self.__dict__.setdefault("_cfun", {})
        if name not in cache:
            outs = outs_fn()
            fn = ca.Function(f"{name}_{self.model.hash}_{self._fingerprint}", [self.x_sx, self.xi_sx],
                             outs)
            cache[name] = CompiledFunction(fn, compile=self.model._compile)
        return cache[name]

    @cached_property
    def _fingerprint(self):
        import hashlib

        h = hashlib.sha256()
        for k, v in sorted(self.desired.to_arrays().items()):
            h.update(k.encode())
            h.update(np.ascontiguousarray(v).tobytes())
        h.update(repr(self.gains).encode())
        return h.hexdigest()[:10]

    def rhs(self, i):
        """Compiled ``(x, xi) -> f_cl,i``."""
        return self._compiled(f"fcl{i}", lambda: [self.sx_closed_loop(i)])

    def rhs_jacobian(self, i):
        """Compiled ``(x, xi) -> (f_cl,i, d f_cl,i / dx)``."""
        def outs():
            f = self.sx_closed_loop(i)
            return [f, ca.jacobian(f, self.x_sx)]
        return self._compiled(f"fclJ{i}", outs)

    def control_and_outputs(self, i):
        """Compiled ``(x, xi) -> (u, decoupling matrix, y, ydot)``."""
        return self._compiled(f"ctl{i}", lambda: list(self._sx[i][:4]))

    def control(self, i, x, xi):
        """``Gamma_i(x, xi)``; raises :class:`SingularDecouplingError` if L_g L_f y is singular."""
        u, A, _, _ = self.control_and_outputs(i)(x, xi)
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] <= 1e-10 * max(s[0], 1.0):
            raise SingularDecouplingError(
                f"phase {i}: decoupling matrix L_g L_f y_{i} is singular (sigma_min "
                f"{s[-1]:.2e}, sigma_max {s[0]:.2e}); choose other outputs H_{i}")
        return u

    def controller(self, xi):
        """``controller(phase, t, x) -> u`` for :meth:`HybridModel.simulate`."""
        xi = check_xi(xi)
        return lambda phase, t, x: self.control(phase, x, xi)
