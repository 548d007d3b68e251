"""Symbolic derivation of the biped's Lagrangian dynamics and contact kinematics (SymEngine).

Everything is derived from the tree of :mod:`walkbmi.model.kinematics` with the model parameters
kept as symbols (their values enter only when code is generated):

* ``D(q)`` from body Jacobians, ``D = sum_b m_b Jv_b^T Jv_b + Jw_b^T I_b Jw_b`` with the angular
  Jacobian ``Jw_b`` in body coordinates (built recursively, so no trigonometric identities are
  needed to keep it small);
* the Coriolis/centrifugal vector from ``C qd = d(D qd)/dq qd - 1/2 d(qd^T D qd)/dq`` and
  ``G = dV/dq``; the bias vector of equation (2) is ``C qd + G``;
* the world position ``p`` of the six foot points, their Jacobians ``J = dp/dq`` and the terms
  ``dJ/dt qd = d(J qd)/dq qd`` of equation (3);
* the stance and swing foot rotation matrices with their world angular-velocity ("rotation-rate")
  Jacobians and ``dJw/dt qd`` (the flat-foot phase fixes the stance foot's orientation);
* the torso frame, the centre of mass, kinetic and potential energy.

SymEngine (SymPy's C++ core) does the bulk; no ``simplify`` is applied to large expressions.
For readable pieces in SymPy see :func:`planar_leg_lagrangian`.
"""
from __future__ import annotations

import symengine as se

from walkbmi.coordinates import N_Q, POINT_NAMES
from walkbmi.model import kinematics
from walkbmi.model.anthropometry import PARAMETER_NAMES

Q = se.symbols(" ".join(f"q{i}" for i in range(N_Q)))
DQ = se.symbols(" ".join(f"dq{i}" for i in range(N_Q)))
PARAMS = {name: se.Symbol(name) for name in PARAMETER_NAMES}


def _rot(axis: str, a):
    c, s = se.cos(a), se.sin(a)
    if axis == "x":
        return se.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return se.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return se.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _vec(t):
    return se.Matrix([[t[0]], [t[1]], [t[2]]])


def _jacobian(f: se.Matrix, x) -> se.Matrix:
    return se.Matrix([[se.diff(fi, xj) for xj in x] for fi in f])


def _dot_jacobian_qd(v: se.Matrix) -> se.Matrix:
    """``d(v)/dq qd`` for a velocity expression ``v = J(q) qd``, i.e. ``dJ/dt qd``."""
    return se.Matrix([[sum((se.diff(vi, qj) * dqj for qj, dqj in zip(Q, DQ)), se.S(0))]
                      for vi in v])


def frames(p=PARAMS):
    """World rotation, origin, world and body angular Jacobians of every body.

    Returns
    -------
    dict
        body name -> dict with ``R`` (3x3), ``o`` (3x1), ``Jw`` (3xn_q world) and
        ``Jw_body`` (3xn_q in body coordinates).
    """
    out = {}
    for b in kinematics.bodies(p):
        if b.parent is None:
            R0, o0 = se.eye(3), se.zeros(3, 1)
            Jw0, Jb0 = se.zeros(3, N_Q), se.zeros(3, N_Q)
        else:
            par = out[b.parent]
            R0, o0, Jw0, Jb0 = par["R"], par["o"], par["Jw"], par["Jw_body"]
        o = o0 + R0 * _vec(b.offset)
        R, Jw, Jb = R0, Jw0, Jb0
        if b.joint is not None:
            e = _vec(kinematics.AXES[b.joint.axis])
            qi = Q[b.joint.index]
            if b.joint.kind == "prismatic":
                o = o + R0 * e * qi
            else:
                Ri = _rot(b.joint.axis, qi)
                R = R0 * Ri
                Jw = se.Matrix(Jw0)
                axis_world = R0 * e
                Jb = Ri.T * Jb0
                for k in range(3):
                    Jw[k, b.joint.index] = Jw[k, b.joint.index] + axis_world[k]
                    Jb[k, b.joint.index] = Jb[k, b.joint.index] + e[k]
        out[b.name] = {"R": R, "o": o, "Jw": Jw, "Jw_body": Jb, "body": b}
    return out


def derive(p=PARAMS) -> dict:
    """Derive every model expression.

    Returns
    -------
    dict
        name -> SymEngine Matrix, in a fixed order: ``D`` (14x14), ``bias`` (= C qd + G, 14x1),
        ``G``, ``p_<point>`` (3x1), ``J_<point>`` (3x14), ``dJdq_<point>`` (3x1) for the six foot
        points, ``R_<leg>_foot``, ``Jw_<leg>_foot``, ``dJwdq_<leg>_foot`` for both feet,
        ``p_torso``, ``R_torso``, ``p_com``, ``J_com``, ``KE``, ``PE`` (1x1).
    """
    fr = frames(p)
    qd = se.Matrix([[d] for d in DQ])
    D = se.zeros(N_Q, N_Q)
    PE = se.S(0)
    mass = se.S(0)
    mcom = se.zeros(3, 1)
    for f in fr.values():
        b = f["body"]
        if b.mass == 0:
            continue
        pc = f["o"] + f["R"] * _vec(b.com)
        Jv = _jacobian(pc, Q)
        Jb = f["Jw_body"]
        I = se.diag(*b.inertia)
        D = D + b.mass * (Jv.T * Jv) + Jb.T * I * Jb
        PE = PE + b.mass * p["g"] * pc[2]
        mass = mass + b.mass
        mcom = mcom + b.mass * pc
    KE = (qd.T * D * qd)[0, 0] / 2
    Dqd = D * qd
    coriolis = _dot_jacobian_qd(Dqd) - se.Matrix([[se.diff(KE, qi)] for qi in Q])
    G = se.Matrix([[se.diff(PE, qi)] for qi in Q])
    out = {"D": D, "bias": coriolis + G, "G": G}
    pts = {pt.name: pt for pt in kinematics.points(p)}
    for name in POINT_NAMES:
        pt = pts[name]
        f = fr[pt.body]
        pos = f["o"] + f["R"] * _vec(pt.position)
        J = _jacobian(pos, Q)
        out[f"p_{name}"] = pos
        out[f"J_{name}"] = J
        out[f"dJdq_{name}"] = _dot_jacobian_qd(J * qd)
    for leg in ("st", "sw"):
        f = fr[f"{leg}_foot"]
        out[f"R_{leg}_foot"] = f["R"]
        out[f"Jw_{leg}_foot"] = f["Jw"]
        out[f"dJwdq_{leg}_foot"] = _dot_jacobian_qd(f["Jw"] * qd)
    out["p_torso"] = fr["torso"]["o"]
    out["R_torso"] = fr["torso"]["R"]
    com = mcom / mass
    out["p_com"] = com
    out["J_com"] = _jacobian(com, Q)
    out["KE"] = se.Matrix([[KE]])
    out["PE"] = se.Matrix([[PE]])
    return out


def planar_leg_lagrangian():
    """A readable SymPy piece for the notebook: Lagrangian of one leg swinging in the sagittal
    plane about a fixed hip (thigh + shank, hip pitch ``q1`` and knee ``q2``).

    Returns
    -------
    dict
        SymPy expressions ``L``, ``D`` (2x2 mass matrix) and the symbols used.
    """
    import sympy as sp

    q1, q2, dq1, dq2 = sp.symbols("q_1 q_2 \\dot{q}_1 \\dot{q}_2")
    m1, m2, l1, c1, c2, I1, I2, g = sp.symbols("m_1 m_2 l_1 c_1 c_2 I_1 I_2 g", positive=True)
    # positions in the (y, z) plane; a positive angle swings the segment forward (+y)
    p1 = sp.Matrix([c1 * sp.sin(q1), -c1 * sp.cos(q1)])
    knee = sp.Matrix([l1 * sp.sin(q1), -l1 * sp.cos(q1)])
    p2 = knee + sp.Matrix([c2 * sp.sin(q1 + q2), -c2 * sp.cos(q1 + q2)])
    qs, dqs = sp.Matrix([q1, q2]), sp.Matrix([dq1, dq2])
    v1, v2 = p1.jacobian(qs) * dqs, p2.jacobian(qs) * dqs
    T = (m1 * v1.dot(v1) + m2 * v2.dot(v2) + I1 * dq1**2 + I2 * (dq1 + dq2) ** 2) / 2
    V = g * (m1 * p1[1] + m2 * p2[1])
    T = sp.simplify(sp.expand(T))
    D = sp.simplify(sp.hessian(T, dqs))
    return {"L": T - V, "T": T, "V": V, "D": D, "q": (q1, q2), "dq": (dq1, dq2)}
