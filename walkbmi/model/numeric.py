"""The numeric biped model: generated code turned into CasADi expressions and fast functions.

>>> from walkbmi.model import BipedModel
>>> model = BipedModel()                      # packaged data and committed generated code
>>> D, bias = model.dynamics(q, qd)           # compiled C, about 10 us
>>> model.sx("J_st_h")                        # CasADi SX in model.q_sx, model.qd_sx, for AD

``BipedModel`` refuses a generated module whose ``INPUT_HASH`` does not match the data file and
derivation sources, and names the one command that fixes it.
"""
from __future__ import annotations

import importlib
import importlib.util
import math
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from walkbmi.compiled import CompiledFunction, cache_dir
from walkbmi.coordinates import N_Q, POINT_NAMES, input_matrix
from walkbmi.model.anthropometry import BipedParameters, default_data_path, load_parameters
from walkbmi.model.codegen import DEFAULT_MODULE, input_hash, write_module


class StaleModelError(RuntimeError):
    """The generated code was made from other data or another version of the derivation."""


def _is_default(data_path) -> bool:
    return data_path is None or Path(data_path).resolve() == default_data_path().resolve()


def generated_module_path(params: BipedParameters, data_path=None) -> Path:
    """Where the generated module for these parameters lives (package for the default data)."""
    if _is_default(data_path):
        return DEFAULT_MODULE
    return cache_dir() / f"biped_{input_hash(params)}.py"


def load_generated(params: BipedParameters, data_path=None, derive_if_missing: bool = True):
    """Import the generated module for ``params`` and check that it is current.

    For the packaged data the committed module is used and a stale one is an error; for another
    data file the module is derived into the cache folder on first use (seconds).

    Raises
    ------
    StaleModelError
        If the module's ``INPUT_HASH`` differs from the hash of the data and derivation sources.
    """
    path = generated_module_path(params, data_path)
    if not _is_default(data_path) and not path.exists() and derive_if_missing:
        write_module(params, path)
    if _is_default(data_path):
        name = "walkbmi.model.generated.biped_default"
        module = importlib.import_module(name)
        if getattr(module, "__file__", None) and module.INPUT_HASH != input_hash(params):
            module = importlib.reload(module)  # regenerated in this process
    else:
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    expected = input_hash(params)
    if module.INPUT_HASH != expected:
        fix = "walkbmi model --regenerate" + ("" if _is_default(data_path)
                                               else f" --data {data_path}")
        raise StaleModelError(
            f"generated model code {path} is stale (hash {module.INPUT_HASH}, data and "
            f"derivation give {expected}); regenerate it with: {fix}")
    return module


class BipedModel:
    """The 14-DOF biped of equations (2)-(3): dynamics, contact kinematics, energy.

    Parameters
    ----------
    data_path : str or Path, optional
        Model data file; the packaged 1.75 m / 75 kg default when omitted.
    compile : bool
        Compile the fast numeric functions to C (cached); False uses CasADi's VM.

    Attributes
    ----------
    params : BipedParameters
    q_sx, qd_sx : casadi.SX
        The 14-vectors of symbols that :meth:`sx` expressions are written in.
    B : ndarray
        The input matrix ``[0; I_8]``.
    """

    def __init__(self, data_path=None, compile: bool = True):
        self.data_path = None if _is_default(data_path) else Path(data_path)
        self.params = load_parameters(data_path)
        self.module = load_generated(self.params, self.data_path)
        self.hash = self.module.INPUT_HASH
        self.B = input_matrix()
        self.n_q = N_Q
        self.m = self.B.shape[1]
        self._compile = compile
        self.q_sx = ca.SX.sym("q", N_Q)
        self.qd_sx = ca.SX.sym("qd", N_Q)
        flat = self.module.evaluate([self.q_sx[i] for i in range(N_Q)],
                                    [self.qd_sx[i] for i in range(N_Q)], ca.sin, ca.cos)
        self._sx = self._unflatten(flat, ca.SX, lambda rows: ca.vertcat(*[ca.horzcat(*r)
                                                                            for r in rows]))

    def _unflatten(self, flat, kind, assemble):
        out, k = {}, 0
        for name, (r, c) in self.module.OUTPUTS.items():
            if name == "D":
                upper = {}
                for i in range(r):
                    for j in range(i, c):
                        upper[i, j] = flat[k]
                        k += 1
                rows = [[upper[min(i, j), max(i, j)] for j in range(c)] for i in range(r)]
            else:
                rows = [flat[k + i * c: k + (i + 1) * c] for i in range(r)]
                k += r * c
            out[name] = assemble(rows)
        return out

    # -- symbolic access (CasADi) --------------------------------------------------------------
    @property
    def output_names(self) -> tuple:
        """Names of all generated outputs (see the generated module's docstring)."""
        return tuple(self.module.OUTPUTS)

    def sx(self, name: str) -> ca.SX:
        """The CasADi SX expression of a generated output, in ``q_sx`` (and ``qd_sx``)."""
        try:
            return self._sx[name]
        except KeyError:
            raise KeyError(f"no generated output {name!r}; have {self.output_names}") from None

    def function(self, name: str, outputs, with_qd: bool = True) -> ca.Function:
        """A CasADi Function ``(q[, qd]) -> outputs`` over generated outputs (for AD or MX)."""
        ins = [self.q_sx, self.qd_sx] if with_qd else [self.q_sx]
        names = ["q", "qd"] if with_qd else ["q"]
        return ca.Function(name, ins, [self.sx(o) for o in outputs], names, list(outputs))

    # -- fast numeric functions ------------------------------------------------------------------
    def compiled(self, name: str, outputs, with_qd: bool = True) -> CompiledFunction:
        """Compiled version of :meth:`function` (cached per model and output set)."""
        key = (name, tuple(outputs), with_qd)
        cache = self.__dict__.setdefault("_compiled", {})
        if key not in cache:
            cache[key] = CompiledFunction(self.function(f"{name}_{self.hash}", outputs, with_qd),
                                          compile=self._compile)
        return cache[key]

    @cached_property
    def _dyn(self):
        return self.compiled("dyn", ("D", "bias"))

    def dynamics(self, q, qd):
        """Mass matrix ``D(q)`` (14x14) and bias ``C(q, qd) qd + G(q)`` (14,)."""
        return self._dyn(q, qd)

    def mass_matrix(self, q) -> np.ndarray:
        """``D(q)``, the symmetric positive-definite 14x14 mass-inertia matrix."""
        return self.compiled("D", ("D",), with_qd=False)(q)[0]

    def bias(self, q, qd) -> np.ndarray:
        """``C(q, qd) qd + G(q)``."""
        return self._dyn(q, qd)[1]

    def gravity(self, q) -> np.ndarray:
        """``G(q)``, gradient of the potential energy."""
        return self.compiled("G", ("G",), with_qd=False)(q)[0]

    def point(self, name: str, q) -> np.ndarray:
        """World position of a foot point (``st_h``, ``st_rt``, ..., ``sw_lt``)."""
        self._check_point(name)
        return self.compiled("points", tuple(f"p_{n}" for n in POINT_NAMES),
                             with_qd=False)(q)[POINT_NAMES.index(name)]

    def points(self, q) -> dict:
        """All six foot points, name -> world position."""
        vals = self.compiled("points", tuple(f"p_{n}" for n in POINT_NAMES), with_qd=False)(q)
        return dict(zip(POINT_NAMES, vals))

    def point_jacobian(self, name: str, q) -> np.ndarray:
        """``J = dp/dq`` (3x14) of a foot point."""
        self._check_point(name)
        return self.compiled(f"J_{name}", (f"J_{name}",), with_qd=False)(q)[0]

    def point_dJdq(self, name: str, q, qd) -> np.ndarray:
        """``dJ/dt qd`` of a foot point, the velocity-product term of equation (3)."""
        self._check_point(name)
        return self.compiled(f"dJdq_{name}", (f"dJdq_{name}",))(q, qd)[0]

    def foot_rotation(self, leg: str, q):
        """Rotation matrix of the ``st`` or ``sw`` foot, its world angular-velocity Jacobian."""
        if leg not in ("st", "sw"):
            raise ValueError(f"leg must be 'st' or 'sw', got {leg!r}")
        return self.compiled(f"R_{leg}", (f"R_{leg}_foot", f"Jw_{leg}_foot"), with_qd=False)(q)

    def energy(self, q, qd) -> tuple[float, float]:
        """Kinetic and potential energy (J)."""
        ke, pe = self.compiled("energy", ("KE", "PE"))(q, qd)
        return float(ke[0]), float(pe[0])

    def com(self, q) -> np.ndarray:
        """World position of the centre of mass."""
        return self.compiled("com", ("p_com",), with_qd=False)(q)[0]

    def torso_frame(self, q):
        """Torso frame origin (midpoint of the hips) and rotation matrix."""
        return self.compiled("torso", ("p_torso", "R_torso"), with_qd=False)(q)

    def evaluate_numpy(self, q, qd=None) -> dict:
        """Every output by the generated code on numpy, vectorized over a batch.

        ``q`` (and ``qd``) may be shaped ``(14,)`` or ``(N, 14)``; outputs get a leading batch
        axis in the second case. This path is independent of CasADi (a cross-check), not fast.
        """
        q = np.asarray(q, dtype=float)
        qd = np.zeros_like(q) if qd is None else np.asarray(qd, dtype=float)
        flat = self.module.evaluate(list(q.T), list(qd.T), np.sin, np.cos)
        batch = q.shape[:-1]
        flat = [np.broadcast_to(np.asarray(v, dtype=float), batch) for v in flat]
        return self._unflatten(flat, np, lambda rows: np.moveaxis(
            np.array([[np.asarray(e) for e in r] for r in rows]), (0, 1), (-2, -1)))

    @staticmethod
    def _check_point(name):
        if name not in POINT_NAMES:
            raise ValueError(f"unknown foot point {name!r}; expected one of {POINT_NAMES}")

    def total_mass(self) -> float:
        """Sum of the segment masses (kg)."""
        return float(sum(self.params.segment_masses().values()))

    def random_state(self, rng: np.random.Generator, scale: float = 1.0):
        """A random (q, qd) with angles in a plausible range (for checks)."""
        q = rng.uniform(-1, 1, N_Q) * scale
        q[3:] *= math.pi / 3
        qd = rng.normal(size=N_Q) * scale
        return q, qd
