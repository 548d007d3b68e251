"""The gait: an exact periodic orbit of the hybrid model with its open-loop inputs, and its file.

File format (``gait.npz``, numpy's zip of arrays):

* ``metadata``: a JSON string: ``format`` ("walkbmi-gait/1"), ``model_hash`` (the
  :attr:`BipedModel.hash` it was made for), ``speed_mps``, ``step_length_m``, ``durations_s``
  ([T1, T2, T3] of the exact orbit), ``heel_lift_theta`` (threshold of the guard S_{2->3}),
  ``solver`` (IPOPT status, iterations, seconds, time split), ``verification`` (figures of
  :func:`walkbmi.gait.verify`), ``options``;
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
    """A gait file is missing, malformed, or was made for another model."""


@dataclass
class Gait:
    """A periodic gait: exact orbit samples per phase, inputs, and metadata."""

    phases: dict  # i -> dict(t, q, qd, u, lam) samples of the exact orbit (phase time)
    inputs: dict  # i -> dict(t, u) collocation input grid (phase time)
    x_start: np.ndarray
    metadata: dict = field(default_factory=dict)

    @property
    def durations(self) -> np.ndarray:
        return np.array(self.metadata["durations_s"])

    @property
    def heel_lift_theta(self) -> float:
        return float(self.metadata["heel_lift_theta"])

    def input_functions(self) -> dict:
        """phase -> ``u(t)`` of phase time (the gait's open-loop inputs)."""
        return {i: input_interpolant(self.inputs[i]["t"], self.inputs[i]["u"]) for i in (1, 2, 3)}

    def open_loop_controller(self):
        """``controller(phase, t, x)`` replaying the inputs, for :meth:`HybridModel.simulate`."""
        fns = self.input_functions()
        return lambda phase, t, x: fns[phase](t)


def save_gait(gait: Gait, path) -> Path:
    """Write atomically (a partial write never replaces a good file)."""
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

    Raises
    ------
    GaitFileError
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
    """The packaged default gait (0.8 m/s, default model)."""
    return Path(str(resources.files("walkbmi.gait") / "data" / "gait_default.npz"))
