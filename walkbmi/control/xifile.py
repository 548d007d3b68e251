"""Controller-parameter files: a designed xi with the orbit it was designed for.

``xi_star.npz`` holds ``xi`` (275,) in the packing of :mod:`walkbmi.control.params` and a JSON
``metadata`` record: the format tag, the model hash, the orbit fingerprint (a hash of the desired
evolution and the output gains: xi means nothing on another orbit), the spectral radii of A at
xi0 and xi, and how it was made. The package ships the default design,
``walkbmi/control/data/xi_star_default.npz``, beside the default orbit and gait.

A plain ``.npy`` array of 275 numbers is accepted too (no provenance, so no check).
"""
from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from walkbmi.control.params import XiError, check_xi
from walkbmi.io import write_npz
from walkbmi.jsonable import jsonable

XI_FORMAT = "walkbmi-xi-1"


def orbit_fingerprint(orbit) -> str:
    """The model hash and the closed loop's fingerprint (desired evolution + gains)."""
    cl = orbit.closed_loop
    return f"{cl.model.hash}:{cl._fingerprint}"


def save_xi(path, xi, orbit, **meta) -> Path:
    """Write ``xi`` with provenance (extra ``meta`` entries must be JSON-serializable)."""
    xi = check_xi(xi)
    record = {"format": XI_FORMAT, "orbit": orbit_fingerprint(orbit),
              "packing": "(vec H1, vec H2, K2, vec H3), H_i[:, 3:] column-major",
              **jsonable(meta)}
    return write_npz(path, xi=xi, metadata=np.array(json.dumps(record)))


def load_xi(path, orbit=None) -> np.ndarray:
    """Read a xi file; with ``orbit`` given, refuse one designed for another orbit or model.

    Raises
    ------
    XiError
        If the file is not a xi file, has the wrong shape, or belongs to another orbit.
    """
    path = Path(path)
    if not path.exists():
        raise XiError(f"xi file {path} does not exist")
    if path.suffix == ".npy":
        return check_xi(np.load(path))
    try:
        with np.load(path, allow_pickle=False) as z:
            xi, meta = z["xi"], json.loads(str(z["metadata"]))
    except (KeyError, ValueError, OSError) as exc:
        raise XiError(f"{path} is not a walkbmi xi file ({exc})") from None
    if meta.get("format") != XI_FORMAT:
        raise XiError(f"{path} is not a walkbmi xi file (format {meta.get('format')!r})")
    if orbit is not None and meta["orbit"] != orbit_fingerprint(orbit):
        raise XiError(f"{path} was designed for another orbit or model ({meta['orbit']}); this "
                      f"orbit is {orbit_fingerprint(orbit)}: run `walkbmi bmi` on it")
    return check_xi(xi)


def xi_metadata(path) -> dict:
    """The metadata record of a xi file."""
    with np.load(path, allow_pickle=False) as z:
        return json.loads(str(z["metadata"]))


def default_xi_path() -> Path:
    return Path(str(resources.files("walkbmi.control") / "data" / "xi_star_default.npz"))


def default_bmi_history_path() -> Path:
    """The packaged checkpoint of the BMI run that made the default xi* (a
    :class:`walkbmi.bmi.iteration.BMIHistory`: every iterate, rho, predicted rho, Ahat, W)."""
    return Path(str(resources.files("walkbmi.control") / "data" / "bmi_history_default.npz"))
