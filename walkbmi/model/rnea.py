"""Recursive Newton-Euler inverse dynamics in CasADi, from the same kinematic tree.

``ID(q, qd, qdd) = D(q) qdd + C(q, qd) qd + G(q)`` in about a tenth of the operations of the
Lagrangian expressions, which makes it the cheap residual for direct collocation (the NLP's
Hessians scale with the expression size). It is checked against the generated ``D`` and
``C qd + G`` in the tests, so the two derivations guard each other.

World-frame vectors throughout; the only prismatic joints are the base's x, y, z slides, whose
parents do not rotate.
"""
from __future__ import annotations

import casadi as ca

from walkbmi.coordinates import N_Q
from walkbmi.model import kinematics


def _rot(axis, a):
    c, s = ca.cos(a), ca.sin(a)
    if axis == "x":
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if axis == "y":
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def inverse_dynamics(params, q, qd, qdd):
    """Generalized forces ``D qdd + C qd + G`` as CasADi expressions (SX or MX inputs).

    Parameters
    ----------
    params : BipedParameters or mapping
        Model parameters (name -> value, as :attr:`BipedParameters.values`).
    q, qd, qdd : casadi.SX or casadi.MX
        Configuration, velocity and acceleration 14-vectors.

    Returns
    -------
    casadi.SX or casadi.MX
        The 14 generalized forces.

    Examples
    --------
    >>> import casadi as ca
    >>> from walkbmi.model.rnea import inverse_dynamics
    >>> q, qd, qdd = (ca.SX.sym(s, 14) for s in ("q", "qd", "qdd"))
    >>> inverse_dynamics(model.params, q, qd, qdd).shape
    (14, 1)
    """
    p = params.values if hasattr(params, "values") else params
    gvec = ca.DM([0, 0, -p["g"]])
    kin = {}
    bodies = kinematics.bodies(p)
    for b in bodies:
        if b.parent is None:
            R0, o0 = ca.DM.eye(3), ca.DM.zeros(3)
            w0 = al0 = v0 = a0 = ca.DM.zeros(3)
        else:
            k = kin[b.parent]
            R0, o0, w0, al0, v0, a0 = k["R"], k["o"], k["w"], k["al"], k["v"], k["a"]
        j = b.joint
        e = R0 @ ca.DM(kinematics.AXES[j.axis])
        r = R0 @ ca.DM(b.offset)
        o = o0 + r
        v = v0 + ca.cross(w0, r)
        a = a0 + ca.cross(al0, r) + ca.cross(w0, ca.cross(w0, r))
        R, w, al = R0, w0, al0
        i = j.index
        if j.kind == "prismatic":
            o, v, a = o + e * q[i], v + e * qd[i], a + e * qdd[i]
        else:
            R = R0 @ _rot(j.axis, q[i])
            w = w0 + e * qd[i]
            al = al0 + e * qdd[i] + ca.cross(w0, e * qd[i])
        kin[b.name] = {"R": R, "o": o, "w": w, "al": al, "v": v, "a": a, "e": e, "body": b}
    force = {b.name: ca.DM.zeros(3) for b in bodies}
    moment = {b.name: ca.DM.zeros(3) for b in bodies}  # about the body frame origin
    tau = [None] * N_Q
    for b in reversed(bodies):
        k = kin[b.name]
        f, n = force[b.name], moment[b.name]
        if b.mass != 0:
            rc = k["R"] @ ca.DM(b.com)
            ac = k["a"] + ca.cross(k["al"], rc) + ca.cross(k["w"], ca.cross(k["w"], rc))
            Iw = k["R"] @ ca.diag(ca.DM(b.inertia)) @ k["R"].T
            fc = b.mass * (ac - gvec)
            f = f + fc
            n = n + Iw @ k["al"] + ca.cross(k["w"], Iw @ k["w"]) + ca.cross(rc, fc)
        e = k["e"]
        tau[b.joint.index] = ca.dot(e, f) if b.joint.kind == "prismatic" else ca.dot(e, n)
        if b.parent is not None:
            d = k["o"] - kin[b.parent]["o"]
            force[b.parent] = force[b.parent] + f
            moment[b.parent] = moment[b.parent] + n + ca.cross(d, f)
    return ca.vertcat(*tau)


def inverse_dynamics_function(params, name: str = "inverse_dynamics") -> ca.Function:
    """``ID(q, qd, qdd) = D(q) qdd + C(q, qd) qd + G(q)`` as an SX CasADi Function.

    Recursive Newton-Euler over the same kinematic tree as the Lagrangian derivation, in about
    a tenth of its operations: the residual of the gait NLP.

    Parameters
    ----------
    params : BipedParameters or mapping
        Model parameters (name -> value).
    name : str
        Name of the CasADi function.

    Returns
    -------
    casadi.Function
        Inputs ``q``, ``qd``, ``qdd`` (14 each), output ``tau`` (14).

    Examples
    --------
    >>> from walkbmi.model import inverse_dynamics_function
    >>> ID = inverse_dynamics_function(model.params)
    >>> rng = np.random.default_rng(1)
    >>> q, qd, qdd = rng.normal(size=(3, 14))
    >>> D, bias = model.dynamics(q, qd)
    >>> tau = np.array(ID(q, qd, qdd)).ravel()
    >>> bool(np.allclose(tau, D @ qdd + bias, atol=1e-9))
    True
    """
    q, qd, qdd = (ca.SX.sym(s, N_Q) for s in ("q", "qd", "qdd"))
    return ca.Function(name, [q, qd, qdd], [inverse_dynamics(params, q, qd, qdd)],
                       ["q", "qd", "qdd"], ["tau"])
