"""The numeric biped model: generated code turned into CasADi expressions and fast functions.

>>> import numpy as np
>>> from walkbmi.model import BipedModel
>>> model = BipedModel()                      # packaged data and committed generated code
>>> q, qd = np.zeros(14), np.zeros(14)
>>> D, bias = model.dynamics(q, qd)           # compiled C, about 10 us
>>> model.sx("J_st_h").shape                  # CasADi SX in model.q_sx, model.qd_sx, for AD
(3, 14)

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
    """The generated code was made from other data or another version of the derivation.

    Raised by :class:`BipedModel` (through :func:`load_generated`); the message names the
    command that regenerates the code (``walkbmi model --regenerate``).

    Examples
    --------
    >>> from walkbmi.model import StaleModelError
    >>> issubclass(StaleModelError, RuntimeError)
    True
    """


def _is_default(data_path) -> bool:
    return data_path is None or Path(data_path).resolve() == default_data_path().resolve()


def generated_module_path(params: BipedParameters, data_path=None) -> Path:
    """Where the generated module for these parameters lives.

    Parameters
    ----------
    params : BipedParameters
        Model parameters.
    data_path : str or Path, optional
        Their data file; None (or the packaged file) for the default data.

    Returns
    -------
    Path
        The committed package module for the default data, else
        ``<cache>/biped_<input hash>.py``.
    """
    if _is_default(data_path):
        return DEFAULT_MODULE
    return cache_dir() / f"biped_{input_hash(params)}.py"


def load_generated(params: BipedParameters, data_path=None, derive_if_missing: bool = True):
    """Import the generated module for ``params`` and check that it is current.

    For the packaged data the committed module is used and a stale one is an error; for another
    data file the module is derived into the cache folder on first use (seconds).

    Parameters
    ----------
    params : BipedParameters
        Model parameters.
    data_path : str or Path, optional
        Their data file; None (or the packaged file) for the default data.
    derive_if_missing : bool
        Derive a missing module for a non-default data file (else importing it fails).

    Returns
    -------
    module
        The generated module (``INPUT_HASH``, ``OUTPUTS``, ``evaluate``, parameter values).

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

    Coordinates and their order are those of :mod:`walkbmi.coordinates`: ``q`` = torso
    (x, y, z, yaw, roll, pitch), then the stance and the swing leg (hip roll, hip pitch, knee,
    ankle pitch); SI units, radians. The numeric methods take numpy arrays and return fresh
    numpy arrays; each compiles its C function on first use (cached on disk).

    Parameters
    ----------
    data_path : str or Path, optional
        Model data file; the packaged 1.75 m / 75 kg default when omitted.
    compile : bool
        Compile the fast numeric functions to C (cached); False uses CasADi's VM.

    Attributes
    ----------
    params : BipedParameters
        The validated SI parameters.
    hash : str
        ``INPUT_HASH`` of the generated code; gait, orbit and xi files record it.
    n_q, m : int
        Number of coordinates (14) and of inputs (8).
    q_sx, qd_sx : casadi.SX
        The 14-vectors of symbols that :meth:`sx` expressions are written in.
    B : ndarray
        The input matrix ``[0; I_8]`` (14x8).

    Raises
    ------
    ModelDataError
        If the data file is missing or invalid.
    StaleModelError
        If the packaged generated code does not match the data and derivation sources.

    Examples
    --------
    >>> from walkbmi.model import BipedModel
    >>> model = BipedModel()
    >>> model.n_q, model.m, round(model.total_mass(), 6)
    (14, 8, 75.0)
    >>> model.B.shape
    (14, 8)
    """

    def __init__(self, data_path=None, compile: bool = True):
        self.data_path = None if _is_default(data_path) else Path(data_path)
        self.params = load_parameters(data_path)
        self.module = load_generated(self.params, self.data_path)
        self.hash = self.module.MODEL_HASH  # of the equations; artifacts record it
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
        """Names of all generated outputs (see the generated module's docstring), in order."""
        return tuple(self.module.OUTPUTS)

    def sx(self, name: str) -> ca.SX:
        """The CasADi SX expression of a generated output, in ``q_sx`` (and ``qd_sx``).

        Parameters
        ----------
        name : str
            One of :attr:`output_names`, e.g. ``"D"``, ``"bias"``, ``"J_st_h"``, ``"p_com"``.

        Returns
        -------
        casadi.SX
            The expression (a column for vectors), for exact derivatives by AD.

        Raises
        ------
        KeyError
            If there is no generated output of that name (the message lists them).

        Examples
        --------
        >>> import casadi as ca
        >>> J = model.sx("J_st_h")
        >>> J.shape
        (3, 14)
        >>> ca.jacobian(model.sx("p_st_h"), model.q_sx).shape  # AD reproduces J
        (3, 14)
        """
        try:
            return self._sx[name]
        except KeyError:
            raise KeyError(f"no generated output {name!r}; have {self.output_names}") from None

    def function(self, name: str, outputs, with_qd: bool = True) -> ca.Function:
        """A CasADi Function ``(q[, qd]) -> outputs`` over generated outputs (for AD or MX).

        Parameters
        ----------
        name : str
            Name of the CasADi function.
        outputs : sequence of str
            Generated output names (see :attr:`output_names`); they name the outputs too.
        with_qd : bool
            Whether the function takes ``qd`` as its second input.

        Returns
        -------
        casadi.Function
            SX function of ``q`` (and ``qd``), evaluated by CasADi's VM.

        Examples
        --------
        >>> f = model.function("com", ["p_com"], with_qd=False)
        >>> print(f)
        com:(q[14])->(p_com[3]) SXFunction
        >>> np.array(f(np.zeros(14))).ravel().round(4)
        array([0.    , 0.0019, 0.0937])
        """
        ins = [self.q_sx, self.qd_sx] if with_qd else [self.q_sx]
        names = ["q", "qd"] if with_qd else ["q"]
        return ca.Function(name, ins, [self.sx(o) for o in outputs], names, list(outputs))

    # -- fast numeric functions ------------------------------------------------------------------
    def compiled(self, name: str, outputs, with_qd: bool = True) -> CompiledFunction:
        """Compiled version of :meth:`function` (cached per model and output set).

        Parameters
        ----------
        name : str
            Name of the function (the model hash is appended for the C symbol).
        outputs : sequence of str
            Generated output names.
        with_qd : bool
            Whether the function takes ``qd`` as its second input.

        Returns
        -------
        CompiledFunction
            Callable on numpy arrays, returning a tuple of numpy arrays (vectors 1-D).

        Examples
        --------
        >>> f = model.compiled("com", ["p_com"], with_qd=False)
        >>> f(np.zeros(14))[0].round(4)
        array([0.    , 0.0019, 0.0937])
        >>> model.compiled("com", ["p_com"], with_qd=False) is f
        True
        """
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
        """Mass matrix and bias vector of equation (2) in one call (compiled C, about 10 us).

        Parameters
        ----------
        q, qd : array_like, shape (14,)
            Configuration and velocity.

        Returns
        -------
        D : ndarray, shape (14, 14)
            ``D(q)``, symmetric positive definite.
        bias : ndarray, shape (14,)
            ``C(q, qd) qd + G(q)``.

        Examples
        --------
        >>> D, bias = model.dynamics(np.zeros(14), np.zeros(14))
        >>> D.shape, bias.shape
        ((14, 14), (14,))
        >>> round(D[2, 2], 6), round(bias[2], 4)  # total mass; its weight at rest
        (75.0, 735.75)
        """
        return self._dyn(q, qd)

    def mass_matrix(self, q) -> np.ndarray:
        """``D(q)``, the symmetric positive-definite 14x14 mass-inertia matrix.

        Parameters
        ----------
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        ndarray, shape (14, 14)
            The mass-inertia matrix.

        Examples
        --------
        >>> D = model.mass_matrix(np.zeros(14))
        >>> bool(np.allclose(D, D.T)), bool(np.all(np.linalg.eigvalsh(D) > 0))
        (True, True)
        """
        return self.compiled("D", ("D",), with_qd=False)(q)[0]

    def bias(self, q, qd) -> np.ndarray:
        """The bias vector ``C(q, qd) qd + G(q)`` of equation (2).

        Parameters
        ----------
        q, qd : array_like, shape (14,)
            Configuration and velocity.

        Returns
        -------
        ndarray, shape (14,)
            Coriolis, centrifugal and gravity forces.

        Examples
        --------
        >>> q, qd = np.zeros(14), np.ones(14)
        >>> bool(np.allclose(model.bias(q, 0 * qd), model.gravity(q)))
        True
        """
        return self._dyn(q, qd)[1]

    def gravity(self, q) -> np.ndarray:
        """``G(q)``, gradient of the potential energy.

        Parameters
        ----------
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        ndarray, shape (14,)
            Generalized gravity forces.

        Examples
        --------
        >>> model.gravity(np.zeros(14))[:3]  # the weight, on the vertical base coordinate
        array([  0.  ,   0.  , 735.75])
        """
        return self.compiled("G", ("G",), with_qd=False)(q)[0]

    def point(self, name: str, q) -> np.ndarray:
        """World position of a foot point.

        Parameters
        ----------
        name : str
            ``st_h``, ``st_rt``, ``st_lt``, ``sw_h``, ``sw_rt`` or ``sw_lt``: heel, right toe,
            left toe of the stance (``st``) or swing (``sw``) foot.
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        ndarray, shape (3,)
            Position (x lateral, y forward, z up), in m.

        Raises
        ------
        ValueError
            If ``name`` is not a foot point.

        Examples
        --------
        >>> model.point("st_h", np.zeros(14))  # torso frame at the origin, legs straight
        array([ 0.167125, -0.0665  , -0.9275  ])
        """
        self._check_point(name)
        return self.compiled("points", tuple(f"p_{n}" for n in POINT_NAMES),
                             with_qd=False)(q)[POINT_NAMES.index(name)]

    def points(self, q) -> dict:
        """All six foot points at once.

        Parameters
        ----------
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        dict
            Point name (``st_h``, ..., ``sw_lt``) -> world position, shape (3,).

        Examples
        --------
        >>> pts = model.points(np.zeros(14))
        >>> list(pts)
        ['st_h', 'st_rt', 'st_lt', 'sw_h', 'sw_rt', 'sw_lt']
        >>> pts["sw_lt"]
        array([-0.21525,  0.1995 , -0.9275 ])
        """
        vals = self.compiled("points", tuple(f"p_{n}" for n in POINT_NAMES), with_qd=False)(q)
        return dict(zip(POINT_NAMES, vals))

    def point_jacobian(self, name: str, q) -> np.ndarray:
        """The Jacobian ``J = dp/dq`` of a foot point.

        Parameters
        ----------
        name : str
            Foot point name (see :meth:`point`).
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        ndarray, shape (3, 14)
            ``dp/dq``.

        Raises
        ------
        ValueError
            If ``name`` is not a foot point.

        Examples
        --------
        >>> J = model.point_jacobian("st_h", np.zeros(14))
        >>> J[:, :3]  # the base translation moves every point one to one
        array([[1., 0., 0.],
               [0., 1., 0.],
               [0., 0., 1.]])
        """
        self._check_point(name)
        return self.compiled(f"J_{name}", (f"J_{name}",), with_qd=False)(q)[0]

    def point_dJdq(self, name: str, q, qd) -> np.ndarray:
        """``dJ/dt qd`` of a foot point, the velocity-product term of equation (3).

        Parameters
        ----------
        name : str
            Foot point name (see :meth:`point`).
        q, qd : array_like, shape (14,)
            Configuration and velocity.

        Returns
        -------
        ndarray, shape (3,)
            The point's acceleration at zero ``qdd``.

        Raises
        ------
        ValueError
            If ``name`` is not a foot point.

        Examples
        --------
        >>> qd = np.zeros(14)
        >>> qd[3] = 1.0  # yaw at 1 rad/s: the heel accelerates towards the vertical axis
        >>> model.point_dJdq("st_h", np.zeros(14), qd)
        array([-0.167125,  0.0665  ,  0.      ])
        """
        self._check_point(name)
        return self.compiled(f"dJdq_{name}", (f"dJdq_{name}",))(q, qd)[0]

    def foot_rotation(self, leg: str, q):
        """Rotation matrix of a foot and its world angular-velocity Jacobian.

        Parameters
        ----------
        leg : {"st", "sw"}
            Stance or swing foot.
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        R : ndarray, shape (3, 3)
            Foot frame to world.
        Jw : ndarray, shape (3, 14)
            ``omega = Jw qd``, the foot's angular velocity in world coordinates.

        Raises
        ------
        ValueError
            If ``leg`` is neither ``"st"`` nor ``"sw"``.

        Examples
        --------
        >>> R, Jw = model.foot_rotation("st", np.zeros(14))
        >>> bool(np.allclose(R, np.eye(3))), Jw.shape
        (True, (3, 14))
        """
        if leg not in ("st", "sw"):
            raise ValueError(f"leg must be 'st' or 'sw', got {leg!r}")
        return self.compiled(f"R_{leg}", (f"R_{leg}_foot", f"Jw_{leg}_foot"), with_qd=False)(q)

    def energy(self, q, qd) -> tuple[float, float]:
        """Kinetic and potential energy.

        Parameters
        ----------
        q, qd : array_like, shape (14,)
            Configuration and velocity.

        Returns
        -------
        kinetic, potential : float
            In J; the potential is ``m g z_com``.

        Examples
        --------
        >>> qd = np.zeros(14)
        >>> qd[1] = 1.0  # everything moves forward at 1 m/s
        >>> ke, pe = model.energy(np.zeros(14), qd)
        >>> round(ke, 6), round(pe, 3)
        (37.5, 68.914)
        """
        ke, pe = self.compiled("energy", ("KE", "PE"))(q, qd)
        return float(ke[0]), float(pe[0])

    def com(self, q) -> np.ndarray:
        """World position of the centre of mass.

        Parameters
        ----------
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        ndarray, shape (3,)
            Position in m.

        Examples
        --------
        >>> model.com(np.zeros(14)).round(4)
        array([0.    , 0.0019, 0.0937])
        """
        return self.compiled("com", ("p_com",), with_qd=False)(q)[0]

    def torso_frame(self, q):
        """Torso frame origin (midpoint of the hips) and rotation matrix.

        Parameters
        ----------
        q : array_like, shape (14,)
            Configuration.

        Returns
        -------
        origin : ndarray, shape (3,)
            Equal to ``q[:3]``.
        R : ndarray, shape (3, 3)
            ``Rz(yaw) Ry(roll) Rx(pitch)``.

        Examples
        --------
        >>> q = np.zeros(14)
        >>> q[:3] = (0.1, 0.2, 0.9)
        >>> origin, R = model.torso_frame(q)
        >>> origin
        array([0.1, 0.2, 0.9])
        """
        return self.compiled("torso", ("p_torso", "R_torso"), with_qd=False)(q)

    def evaluate_numpy(self, q, qd=None) -> dict:
        """Every output by the generated code on numpy, vectorized over a batch.

        This path is independent of CasADi (a cross-check), not fast.

        Parameters
        ----------
        q : array_like, shape (14,) or (N, 14)
            Configuration(s).
        qd : array_like, optional
            Velocities shaped like ``q``; zero when omitted.

        Returns
        -------
        dict
            Output name -> ndarray, with a leading batch axis ``N`` for batched input (column
            vectors keep their trailing axis, e.g. ``p_com`` is (N, 3, 1)).

        Examples
        --------
        >>> out = model.evaluate_numpy(np.zeros((5, 14)))
        >>> out["D"].shape, out["p_com"].shape
        ((5, 14, 14), (5, 3, 1))
        >>> bool(np.allclose(out["D"][0], model.mass_matrix(np.zeros(14))))
        True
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
        """Sum of the segment masses.

        Returns
        -------
        float
            In kg; equals the data file's body mass.

        Examples
        --------
        >>> round(model.total_mass(), 9)
        75.0
        """
        return float(sum(self.params.segment_masses().values()))

    def random_state(self, rng: np.random.Generator, scale: float = 1.0):
        """A random state with angles in a plausible range (for checks).

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of randomness.
        scale : float
            Scales the uniform positions and the normal velocities.

        Returns
        -------
        q, qd : ndarray, shape (14,)
            Positions uniform in ``[-scale, scale]`` (angles times pi/3), normal velocities.

        Examples
        --------
        >>> q, qd = model.random_state(np.random.default_rng(0))
        >>> q.shape, bool(np.all(np.abs(q[3:]) <= np.pi / 3))
        ((14,), True)
        """
        q = rng.uniform(-1, 1, N_Q) * scale
        q[3:] *= math.pi / 3
        qd = rng.normal(size=N_Q) * scale
        return q, qd
