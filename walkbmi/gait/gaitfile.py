"""The gait: an exact periodic orbit of the hybrid model with its open-loop inputs, and its file.

File format (``gait.npz``, numpy's zip of arrays):

* ``metadata``: a JSON string: ``format`` ("walkbmi-gait/1"), ``model_hash`` (the
  :attr:`BipedModel.hash` it was made for), ``speed_mps``, ``step_length_m``, ``durations_s``
  ([T1, T2, T3] of the exact orbit), ``achieved_speed_mps``, ``heel_lift_theta`` (threshold
  of the guard S_{2->3}), ``solver`` (IPOPT status, iterations, seconds, time split),
  ``collocation_durations_s``, ``polish`` (residual, iterations, history, seconds),
  ``collocation_resimulation`` (figures of :func:`walkbmi.gait.verify_gait` for the raw
  collocation solution), ``verification`` (figures of :func:`walkbmi.gait.verify_exact` for
  the exact orbit), ``options`` (the :class:`GaitOptions`), ``total_seconds``;
* per phase ``i`` in 1, 2, 3: ``input_t_i``, ``input_u_i`` (the collocation's inputs on its
  node/midpoint grid of phase time: they define ``u_i(t)`` exactly, see
  :func:`walkbmi.gait.verify.input_interpolant`), and samples of the exact orbit ``t_i`` (phase
  time), ``q_i``, ``qd_i``, ``u_i``, ``lam_i``;
* ``x_start``: the orbit's state at the start of phase 1 (after the relabeling).

Loading a gait made for another model is refused: regenerate it with ``walkbmi gait``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from walkbmi.gait.verify import input_interpolant
from walkbmi.io import write_npz

FORMAT = "walkbmi-gait/1"


class GaitFileError(ValueError):
    """A gait file is missing, malformed, or was made for another model.

    Examples
    --------
    >>> from walkbmi.gait import GaitFileError, load_gait
    >>> try:
    ...     load_gait("no-such-gait.npz")
    ... except GaitFileError as exc:
    ...     print(exc)
    gait file not found: no-such-gait.npz (make one with `walkbmi gait`)
    """


@dataclass
class Gait:
    """A periodic gait: exact orbit samples per phase, inputs, and metadata.

    Times are phase times (each phase starts at 0). Phases are 1 (heel roll), 2 (flat foot)
    and 3 (toe roll); ``x_start`` is the state at the start of phase 1, after the relabeling.

    Parameters
    ----------
    phases : dict
        Phase -> dict of samples of the exact orbit: ``t`` (N,), ``q``, ``qd`` (N, 14),
        ``u`` (N, 8), ``lam`` (N, k_i) contact forces.
    inputs : dict
        Phase -> dict ``t``, ``u``: the collocation's inputs on its node/midpoint grid, which
        define ``u_i(t)`` (:func:`input_interpolant`).
    x_start : ndarray, shape (28,)
        The orbit's state at the start of phase 1.
    metadata : dict
        The file's metadata (see :mod:`walkbmi.gait.gaitfile`).

    Examples
    --------
    >>> from walkbmi.gait import default_gait_path, load_gait
    >>> gait = load_gait(default_gait_path(), model)
    >>> gait.durations.round(3), round(gait.metadata["step_length_m"], 3)
    (array([0.129, 0.271, 0.1  ]), 0.4)
    >>> gait.phases[2]["q"].shape, gait.phases[2]["lam"].shape  # flat foot: force and moment
    ((61, 14), (61, 6))
    """

    phases: dict  # i -> dict(t, q, qd, u, lam) samples of the exact orbit (phase time)
    inputs: dict  # i -> dict(t, u) collocation input grid (phase time)
    x_start: np.ndarray
    metadata: dict = field(default_factory=dict)

    @property
    def durations(self) -> np.ndarray:
        """Durations ``[T1, T2, T3]`` of the exact orbit's phases, in s."""
        return np.array(self.metadata["durations_s"])

    @property
    def heel_lift_theta(self) -> float:
        """Threshold of the heel-lift guard S_{2->3} (phasing variable theta, in m)."""
        return float(self.metadata["heel_lift_theta"])

    def leg_starts(self) -> dict | None:
        """Where the polish's shooting legs start, for a gait polished on legs.

        Returns
        -------
        dict or None
            Phase -> list of ``(phase time, 28-state)`` of the polished orbit, the phase's start
            first (``metadata["polish"]["leg_starts"]``); None for a gait polished on whole
            phases.

        Examples
        --------
        >>> gait.leg_starts() is None  # the packaged gait: one leg per phase
        True
        """
        saved = (self.metadata.get("polish") or {}).get("leg_starts")
        if not saved:
            return None
        return {i: [(row[0], np.asarray(row[1:], dtype=float)) for row in saved[str(i)]]
                for i in (1, 2, 3)}

    def input_functions(self) -> dict:
        """The gait's open-loop inputs as functions of phase time.

        Returns
        -------
        dict
            Phase -> ``u(t)``, returning an (8,) array of joint torques (N m).

        Examples
        --------
        >>> u = gait.input_functions()
        >>> u[2](0.1).shape, bool(np.allclose(u[1](0.0), gait.inputs[1]["u"][0]))
        ((8,), True)
        """
        return {i: input_interpolant(self.inputs[i]["t"], self.inputs[i]["u"]) for i in (1, 2, 3)}

    def open_loop_controller(self):
        """A controller replaying the inputs, for :meth:`HybridModel.simulate`.

        Returns
        -------
        callable
            ``controller(phase, t, x) -> u``, with ``t`` the phase time; ``x`` is ignored.

        Examples
        --------
        >>> controller = gait.open_loop_controller()
        >>> bool(np.allclose(controller(1, 0.0, gait.x_start), gait.inputs[1]["u"][0]))
        True
        """
        fns = self.input_functions()
        return lambda phase, t, x: fns[phase](t)


def save_gait(gait: Gait, path) -> Path:
    """Write a gait file atomically (a partial write never replaces a good file).

    Parameters
    ----------
    gait : Gait
        The gait.
    path : str or Path
        File to write (``.npz``; parent folders are created).

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.gait import load_gait, save_gait
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = save_gait(gait, Path(tmp) / "gait.npz")
    ...     again = load_gait(path, model)
    >>> bool(np.array_equal(again.x_start, gait.x_start)), again.metadata == gait.metadata
    (True, True)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"metadata": np.array(json.dumps(gait.metadata)), "x_start": gait.x_start}
    for i in (1, 2, 3):
        arrays[f"input_t_{i}"] = gait.inputs[i]["t"]
        arrays[f"input_u_{i}"] = gait.inputs[i]["u"]
        for key in ("t", "q", "qd", "u", "lam"):
            arrays[f"{key}_{i}"] = gait.phases[i][key]
    return write_npz(path, compressed=True, **arrays)


def load_gait(path, model=None) -> Gait:
    """Read a gait file; with ``model``, refuse a gait made for another model.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file (:func:`default_gait_path` for the packaged one).
    model : BipedModel, optional
        When given, the file's ``model_hash`` must equal ``model.hash``.

    Returns
    -------
    Gait
        The gait.

    Raises
    ------
    GaitFileError
        If the file is missing, unreadable, of another format, or made for another model.

    Examples
    --------
    >>> from walkbmi.gait import default_gait_path, load_gait
    >>> gait = load_gait(default_gait_path(), model)
    >>> gait.metadata["format"], gait.metadata["speed_mps"], gait.x_start.shape
    ('walkbmi-gait/1', 0.8, (28,))
    """
    path = Path(path)
    if not path.exists():
        raise GaitFileError(f"gait file not found: {path} (make one with `walkbmi gait`)")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["metadata"]))
            arr = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same clear error
        raise GaitFileError(f"{path} is not a walkbmi gait file: {exc}") from None
    if meta.get("format") != FORMAT:
        raise GaitFileError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    if model is not None and meta.get("model_hash") != model.hash:
        raise GaitFileError(
            f"{path} was made for model {meta.get('model_hash')}, but the current model is "
            f"{model.hash}; make a gait for this model with `walkbmi gait`")
    phases = {i: {k: arr[f"{k}_{i}"] for k in ("t", "q", "qd", "u", "lam")} for i in (1, 2, 3)}
    inputs = {i: {"t": arr[f"input_t_{i}"], "u": arr[f"input_u_{i}"]} for i in (1, 2, 3)}
    return Gait(phases, inputs, arr["x_start"], meta)


def default_gait_path() -> Path:
    """Path of the packaged default gait (0.8 m/s, default model).

    Returns
    -------
    Path
        ``walkbmi/gait/data/gait_default.npz``.

    Examples
    --------
    >>> from walkbmi.gait import default_gait_path
    >>> default_gait_path().name, default_gait_path().exists()
    ('gait_default.npz', True)
    """
    return Path(str(resources.files("walkbmi.gait") / "data" / "gait_default.npz"))
