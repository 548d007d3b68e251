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
    """The model hash and the closed loop's fingerprint (desired evolution + gains).

    Parameters
    ----------
    orbit : walkbmi.poincare.Orbit
        The orbit a xi is designed for.

    Returns
    -------
    str
        ``"<model hash>:<closed-loop fingerprint>"``, recorded in every xi file.

    Examples
    --------
    >>> from walkbmi.control import orbit_fingerprint
    >>> orbit_fingerprint(orbit) == f"{model.hash}:{orbit.closed_loop._fingerprint}"
    True
    """
    cl = orbit.closed_loop
    return f"{cl.model.hash}:{cl._fingerprint}"


def save_xi(path, xi, orbit, **meta) -> Path:
    """Write ``xi`` with provenance, atomically.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file to write.
    xi : array_like, shape (275,)
        Controller parameters (checked by :func:`walkbmi.control.check_xi`).
    orbit : walkbmi.poincare.Orbit
        The orbit ``xi`` was designed for (its :func:`orbit_fingerprint` is recorded).
    **meta
        Extra metadata entries (made JSON-serializable by :func:`walkbmi.jsonable.jsonable`).

    Returns
    -------
    Path
        The file written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.control import load_xi, save_xi, xi0, xi_metadata
    >>> path = save_xi(Path(tempfile.mkdtemp()) / "xi.npz", xi0(), orbit, made_by="example")
    >>> bool(np.array_equal(load_xi(path, orbit), xi0())), xi_metadata(path)["made_by"]
    (True, 'example')
    """
    xi = check_xi(xi)
    record = {"format": XI_FORMAT, "orbit": orbit_fingerprint(orbit),
              "packing": "(vec H1, vec H2, K2, vec H3), H_i[:, 3:] column-major",
              **jsonable(meta)}
    return write_npz(path, xi=xi, metadata=np.array(json.dumps(record)))


def load_xi(path, orbit=None) -> np.ndarray:
    """Read a xi file; with ``orbit`` given, refuse one designed for another orbit or model.

    Parameters
    ----------
    path : str or Path
        A ``.npz`` written by :func:`save_xi` (:func:`default_xi_path` for the packaged xi*),
        or a plain ``.npy`` array of 275 numbers (no provenance, so no check).
    orbit : walkbmi.poincare.Orbit, optional
        When given, the file's orbit fingerprint must be this orbit's.

    Returns
    -------
    ndarray, shape (275,)
        The controller parameters.

    Raises
    ------
    XiError
        If the file is missing, is not a xi file, has the wrong shape, or belongs to another
        orbit.

    Examples
    --------
    >>> from walkbmi.control import default_xi_path, load_xi
    >>> xi_star = load_xi(default_xi_path(), orbit)
    >>> xi_star.shape
    (275,)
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
    """The metadata record of a xi file.

    Parameters
    ----------
    path : str or Path
        A ``.npz`` written by :func:`save_xi`.

    Returns
    -------
    dict
        ``format``, ``orbit`` (fingerprint), ``packing`` and what the writer added (for the
        packaged xi*: ``rho``, ``rho_xi0``, ``iterations``, ``made_by``, ...).

    Examples
    --------
    >>> from walkbmi.control import default_xi_path, xi_metadata
    >>> meta = xi_metadata(default_xi_path())
    >>> round(meta["rho_xi0"], 4), round(meta["rho"], 4), meta["iterations"]
    (1.0005, 0.7323, 8)
    """
    with np.load(path, allow_pickle=False) as z:
        return json.loads(str(z["metadata"]))


#: the packaged designs: the rho design of ``walkbmi design`` and the H-infinity design made
#: from it for uneven ground (``walkbmi bmi --objective hinf --xi <the rho design>``)
PACKAGED_OBJECTIVES = ("rho", "hinf")


def _packaged(objective: str, stem: str) -> Path:
    if objective not in PACKAGED_OBJECTIVES:
        raise ValueError(f"no packaged design for objective {objective!r}; packaged: "
                         f"{', '.join(PACKAGED_OBJECTIVES)}")
    name = f"{stem}_default.npz" if objective == "rho" else f"{stem}_{objective}_default.npz"
    return Path(str(resources.files("walkbmi.control") / "data" / name))


def default_xi_path(objective: str = "rho") -> Path:
    """The packaged xi* for the packaged orbit.

    Parameters
    ----------
    objective : {"rho", "hinf"}
        ``"rho"``: the design of ``walkbmi design`` (the iterative BMI on rho(A));
        ``"hinf"``: the H-infinity design for uneven ground started from it
        (:mod:`walkbmi.bmi.robust`, notebook 10).

    Returns
    -------
    Path
        ``walkbmi/control/data/xi_star_default.npz`` or ``xi_star_hinf_default.npz``.

    Raises
    ------
    ValueError
        For an objective with no packaged design.

    Examples
    --------
    >>> from walkbmi.control import default_xi_path
    >>> default_xi_path().name, default_xi_path("hinf").name
    ('xi_star_default.npz', 'xi_star_hinf_default.npz')
    """
    return _packaged(objective, "xi_star")


def default_bmi_history_path(objective: str = "rho") -> Path:
    """The packaged checkpoint of the BMI run that made a packaged xi* (a
    :class:`walkbmi.bmi.BMIHistory`: every iterate, rho, predicted rho, Ahat, W).

    Parameters
    ----------
    objective : {"rho", "hinf"}
        Which packaged design (:func:`default_xi_path`).

    Returns
    -------
    Path
        ``walkbmi/control/data/bmi_history_default.npz`` or ``bmi_history_hinf_default.npz``.

    Raises
    ------
    ValueError
        For an objective with no packaged design.

    Examples
    --------
    >>> from walkbmi.bmi import BMIHistory
    >>> from walkbmi.control import default_bmi_history_path
    >>> [round(r, 4) for r in BMIHistory.load(default_bmi_history_path()).rho]
    [1.0005, 0.9463, 0.8809, 0.8509, 0.8158, 0.8023, 0.7789, 0.7549, 0.7323]
    >>> [round(g, 1) for g in BMIHistory.load(default_bmi_history_path("hinf")).norm_true][::4]
    [171.8, 92.8, 62.2]
    """
    return _packaged(objective, "bmi_history")
