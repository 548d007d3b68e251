"""Independent check of the generated model against Pinocchio, loading walkbmi's own URDF.

Pinocchio's CRBA gives ``D(q)``, its RNEA with zero acceleration ``C(q, qd) qd + G(q)``, and its
frame kinematics the foot points, their Jacobians and ``dJ/dt qd`` (classical acceleration at
zero joint acceleration). Errors are reported scaled by the size of the entries compared:
``max|a - b| / max(1, max|b|)``.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from walkbmi.coordinates import N_Q, POINT_NAMES, Q_NAMES
from walkbmi.model import kinematics
from walkbmi.model.urdf import write_urdf


def _scaled_err(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


class PinocchioReference:
    """Pinocchio model of the exported URDF with walkbmi's coordinate order.

    Parameters
    ----------
    model : BipedModel
        The model whose URDF Pinocchio loads.

    Raises
    ------
    ImportError
        If Pinocchio (``pip install pin``) is not installed.
    """

    def __init__(self, model):
        import pinocchio as pin

        self.pin = pin
        with tempfile.TemporaryDirectory() as tmp:
            path = write_urdf(model.params, Path(tmp) / "walkbmi_biped.urdf")
            self.model = pin.buildModelFromUrdf(str(path))
        self.data = self.model.createData()
        self.model.gravity.linear = np.array([0.0, 0.0, -model.params["g"]])
        joint_names = {b.joint.index: b.joint.name for b in kinematics.bodies(model.params.values)}
        #: pinocchio q index of each walkbmi coordinate
        self.perm = np.array([self.model.joints[self.model.getJointId(joint_names[i])].idx_q
                              for i in range(N_Q)])
        assert self.model.nq == N_Q and sorted(self.perm) == list(range(N_Q)), Q_NAMES
        self.frames = {n: self.model.getFrameId(n) for n in POINT_NAMES}
        self.feet = {leg: self.model.getFrameId(f"{leg}_foot") for leg in ("st", "sw")}

    def to_pin(self, v):
        """Reorder a 14-vector from walkbmi's coordinate order to Pinocchio's."""
        out = np.empty(N_Q)
        out[self.perm] = v
        return out

    def from_pin_matrix(self, M):
        """Reorder rows and columns of a pinocchio n_v x n_v matrix to walkbmi's order."""
        return M[np.ix_(self.perm, self.perm)]

    def evaluate(self, q, qd) -> dict:
        """D, bias, foot points, Jacobians and dJ/dt qd in walkbmi's coordinate order."""
        pin, m, d = self.pin, self.model, self.data
        qp, vp = self.to_pin(q), self.to_pin(qd)
        M = pin.crba(m, d, qp)
        M = np.triu(M) + np.triu(M, 1).T
        out = {"D": self.from_pin_matrix(M),
               "bias": pin.rnea(m, d, qp, vp, np.zeros(N_Q))[self.perm]}
        pin.forwardKinematics(m, d, qp, vp, np.zeros(N_Q))
        pin.updateFramePlacements(m, d)
        pin.computeJointJacobians(m, d, qp)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for name, fid in list(self.frames.items()) + [(f"{k}_foot", v)
                                                       for k, v in self.feet.items()]:
            J = pin.getFrameJacobian(m, d, fid, frame)[:, self.perm]
            acc = pin.getFrameClassicalAcceleration(m, d, fid, frame)
            out[f"p_{name}"] = d.oMf[fid].translation.copy()
            out[f"R_{name}"] = d.oMf[fid].rotation.copy()
            out[f"J_{name}"] = J[:3]
            out[f"Jw_{name}"] = J[3:]
            out[f"dJdq_{name}"] = acc.linear.copy()
            out[f"dJwdq_{name}"] = acc.angular.copy()
        return out


def crosscheck(model, n_states: int = 20, seed=None) -> dict:
    """Compare the generated model with Pinocchio at ``n_states`` random states.

    Pinocchio loads walkbmi's own URDF (:func:`walkbmi.model.write_urdf`); errors are scaled
    by the size of the entries compared, ``max|a - b| / max(1, max|b|)``.

    Parameters
    ----------
    model : BipedModel
        The model to check.
    n_states : int
        Number of random states (:meth:`BipedModel.random_state`).
    seed : int, optional
        Seed of the random states; fresh ones when omitted.

    Returns
    -------
    dict
        ``D_max_err``, ``bias_max_err``, ``points_max_err``, ``jacobian_max_err`` (point and
        rotation-rate Jacobians and their dJ/dt qd terms), ``rotation_max_err``, ``n_states``:
        each the largest scaled error over the states.

    Raises
    ------
    ImportError
        If Pinocchio (``pip install pin``, in the ``check`` extra) is not installed.

    Examples
    --------
    >>> from walkbmi.model import crosscheck
    >>> errs = crosscheck(model, n_states=2, seed=0)
    >>> errs["n_states"], max(v for k, v in errs.items() if k.endswith("_err")) < 1e-12
    (2, True)
    """
    ref = PinocchioReference(model)
    rng = np.random.default_rng(seed)
    errs = {k: 0.0 for k in ("D_max_err", "bias_max_err", "points_max_err",
                             "jacobian_max_err", "rotation_max_err")}
    pt_fn = model.compiled("xcheck_q", tuple(
        [f"p_{n}" for n in POINT_NAMES] + [f"J_{n}" for n in POINT_NAMES]
        + [f"R_{leg}_foot" for leg in ("st", "sw")] + [f"Jw_{leg}_foot" for leg in ("st", "sw")]),
        with_qd=False)
    dj_fn = model.compiled("xcheck_qd", tuple(
        [f"dJdq_{n}" for n in POINT_NAMES] + [f"dJwdq_{leg}_foot" for leg in ("st", "sw")]))
    for _ in range(n_states):
        q, qd = model.random_state(rng)
        r = ref.evaluate(q, qd)
        D, bias = model.dynamics(q, qd)
        vals = pt_fn(q)
        dvals = dj_fn(q, qd)
        n = len(POINT_NAMES)
        e = {
            "D_max_err": _scaled_err(D, r["D"]),
            "bias_max_err": _scaled_err(bias, r["bias"]),
            "points_max_err": max(_scaled_err(vals[i], r[f"p_{nm}"])
                                  for i, nm in enumerate(POINT_NAMES)),
            "jacobian_max_err": max(
                [_scaled_err(vals[n + i], r[f"J_{nm}"]) for i, nm in enumerate(POINT_NAMES)]
                + [_scaled_err(vals[2 * n + 2 + k], r[f"Jw_{leg}_foot"])
                   for k, leg in enumerate(("st", "sw"))]
                + [_scaled_err(dvals[i], r[f"dJdq_{nm}"]) for i, nm in enumerate(POINT_NAMES)]
                + [_scaled_err(dvals[n + k], r[f"dJwdq_{leg}_foot"])
                   for k, leg in enumerate(("st", "sw"))]),
            "rotation_max_err": max(_scaled_err(vals[2 * n + k], r[f"R_{leg}_foot"])
                                    for k, leg in enumerate(("st", "sw"))),
        }
        for k, v in e.items():
            errs[k] = max(errs[k], v)
    errs["n_states"] = n_states
    return errs
