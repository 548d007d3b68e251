"""Anthropometric data: load the data file, validate it, and turn it into SI model parameters.

The data file (JSON, default ``walkbmi/model/data/human_default.json``) holds a subject's height
and mass and, per segment, the fractions of Winter's Table 4.1. Any segment may instead give
explicit SI values (``mass_kg``, ``length_m``, ``inertia_kgm2`` = principal moments about the
segment's x, y, z axes through its COM), which take precedence over the fractions.

All derived quantities live in :class:`BipedParameters`, a flat, ordered mapping from parameter
name to value; the symbolic derivation uses the same names as symbols.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

SEGMENTS = ("torso", "thigh", "shank", "foot")
#: the segment axis that is the long axis (torso, thigh and shank point up/down; the foot forward)
LONG_AXIS = {"torso": 2, "thigh": 2, "shank": 2, "foot": 1}

#: ordered names of the model parameters (the symbols of the derivation)
PARAMETER_NAMES = (
    "g",
    "m_torso", "c_torso", "Ixx_torso", "Iyy_torso", "Izz_torso",
    "hip_half_width",
    "m_thigh", "l_thigh", "c_thigh", "Ixx_thigh", "Iyy_thigh", "Izz_thigh",
    "m_shank", "l_shank", "c_shank", "Ixx_shank", "Iyy_shank", "Izz_shank",
    "m_foot", "foot_com_y", "foot_com_z", "Ixx_foot", "Iyy_foot", "Izz_foot",
    "ankle_height", "heel_back", "toe_front", "toe_half_width",
)


class ModelDataError(ValueError):
    """A model data file is missing a field or holds a physically impossible value.

    Examples
    --------
    >>> from walkbmi.model import ModelDataError, load_parameters
    >>> try:
    ...     load_parameters("no-such-data.json")
    ... except ModelDataError as exc:
    ...     print(exc)
    data file not found: no-such-data.json
    """


def default_data_path() -> Path:
    """Path of the packaged default data file (1.75 m, 75 kg adult)."""
    return Path(str(resources.files("walkbmi.model") / "data" / "human_default.json"))


@dataclass(frozen=True)
class BipedParameters:
    """Validated SI parameters of the 14-DOF biped.

    Made by :func:`load_parameters`; ``params[name]`` is ``params.values[name]``.

    Parameters
    ----------
    values : dict
        Parameter name -> value in SI units, ordered as :data:`PARAMETER_NAMES`.
    height_m, mass_kg : float
        The subject's height and body mass from the data file.
    data : dict
        The raw data file contents (for provenance).

    Examples
    --------
    >>> from walkbmi.model import load_parameters
    >>> params = load_parameters()
    >>> params.height_m, params.mass_kg, round(params["l_thigh"], 4)
    (1.75, 75.0, 0.4287)
    """

    values: dict
    height_m: float
    mass_kg: float
    data: dict = field(repr=False)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def data_hash(self) -> str:
        """SHA-256 of the canonical JSON of the data file contents.

        Returns
        -------
        str
            64 hexadecimal digits; equal for files that differ only in formatting or key order.

        Examples
        --------
        >>> from walkbmi.model import load_parameters
        >>> load_parameters().data_hash()[:16]
        'ba8d8b94dcf787b7'
        """
        return hashlib.sha256(canonical_json(self.data).encode()).hexdigest()

    def segment_masses(self) -> dict:
        """Mass of each body in kg (both legs counted), summing to the body mass.

        Returns
        -------
        dict
            ``torso``, ``thighs``, ``shanks``, ``feet`` -> kg.

        Examples
        --------
        >>> from walkbmi.model import load_parameters
        >>> masses = load_parameters().segment_masses()
        >>> {k: round(m, 2) for k, m in masses.items()}, round(sum(masses.values()), 6)
        ({'torso': 50.85, 'thighs': 15.0, 'shanks': 6.97, 'feet': 2.18}, 75.0)
        """
        v = self.values
        return {"torso": v["m_torso"], "thighs": 2 * v["m_thigh"],
                "shanks": 2 * v["m_shank"], "feet": 2 * v["m_foot"]}

    def table(self) -> list[tuple[str, float, str]]:
        """Rows (name, value, unit) for display.

        Returns
        -------
        list of tuple
            ``(name, value, unit)`` for every parameter, in the order of :data:`PARAMETER_NAMES`.

        Examples
        --------
        >>> from walkbmi.model import load_parameters
        >>> rows = load_parameters().table()
        >>> len(rows), rows[:2]
        (29, [('g', 9.81, 'm/s^2'), ('m_torso', 50.85, 'kg')])
        """
        def unit(n):
            if n == "g":
                return "m/s^2"
            if n.startswith("m_"):
                return "kg"
            if n.startswith("I"):
                return "kg m^2"
            return "m"
        return [(n, v, unit(n)) for n, v in self.values.items()]


def canonical_json(obj) -> str:
    """JSON with sorted keys and no whitespace, so equal contents hash equally."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def _number(container: dict, key: str, where: str, positive: bool = True) -> float:
    if key not in container:
        raise ModelDataError(f"{where}.{key}: missing")
    value = container[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ModelDataError(f"{where}.{key}: must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ModelDataError(f"{where}.{key}: must be positive, got {value!r}")
    return float(value)


def _check_inertia(moments, where: str) -> tuple[float, float, float]:
    if not (isinstance(moments, (list, tuple)) and len(moments) == 3):
        raise ModelDataError(f"{where}: must be a list of 3 principal moments, got {moments!r}")
    vals = []
    for k, m in enumerate(moments):
        vals.append(_number({"I": m}, "I", f"{where}[{k}]"))
    a, b, c = vals
    tol = 1e-12 * (a + b + c)
    if a + b < c - tol or b + c < a - tol or a + c < b - tol:
        raise ModelDataError(
            f"{where}: principal moments {vals} violate the triangle inequality "
            "(each must be at most the sum of the other two)")
    return a, b, c


def _segment(data: dict, name: str) -> dict:
    """Mass, length, COM distance and principal moments of one segment, in SI units."""
    H = data["height_m"]
    M = data["mass_kg"]
    where = f"segments.{name}"
    seg = data.get("segments", {}).get(name)
    if not isinstance(seg, dict):
        raise ModelDataError(f"{where}: missing")
    mass = _number(seg, "mass_kg", where) if "mass_kg" in seg else \
        _number(seg, "mass_fraction", where) * M
    length = _number(seg, "length_m", where) if "length_m" in seg else \
        _number(seg, "length_fraction", where) * H
    com_fraction = _number(seg, "com_fraction", where)
    if com_fraction >= 1:
        raise ModelDataError(f"{where}.com_fraction: must lie in (0, 1), got {com_fraction}")
    if "inertia_kgm2" in seg:
        moments = _check_inertia(seg["inertia_kgm2"], f"{where}.inertia_kgm2")
    else:
        k = _number(seg, "gyration_fraction", where) * length
        r = _number(seg, "longitudinal_gyration_ratio", where)
        moments = [mass * k * k] * 3
        moments[LONG_AXIS[name]] = mass * (r * k) ** 2
        moments = _check_inertia(moments, f"{where} (from gyration_fraction and "
                                          "longitudinal_gyration_ratio)")
    return {"mass": mass, "length": length, "com": com_fraction * length, "I": moments}


def parameters_from_data(data: dict) -> BipedParameters:
    """Validate a data dictionary and compute the model parameters.

    Raises
    ------
    ModelDataError
        Naming the offending field, for a missing or non-positive mass or length or an inertia
        that violates the triangle inequality.
    """
    if not isinstance(data, dict):
        raise ModelDataError("data file: top level must be a JSON object")
    H = _number(data, "height_m", "data")
    M = _number(data, "mass_kg", "data")
    g = _number(data, "gravity_mps2", "data")
    geo = data.get("geometry")
    if not isinstance(geo, dict):
        raise ModelDataError("geometry: missing")
    segs = {name: _segment(data, name) for name in SEGMENTS}
    total = segs["torso"]["mass"] + 2 * sum(segs[s]["mass"] for s in ("thigh", "shank", "foot"))
    if abs(total - M) > 1e-9 * M:
        raise ModelDataError(
            f"segments: masses sum to {total:.6g} kg (torso + 2 x (thigh + shank + foot)), "
            f"but mass_kg is {M:.6g} kg")
    ankle_h = _number(geo, "ankle_height_fraction", "geometry") * H
    foot_w = _number(geo, "foot_width_fraction", "geometry") * H
    heel_frac = _number(geo, "heel_to_ankle_fraction", "geometry")
    if heel_frac >= 1:
        raise ModelDataError(f"geometry.heel_to_ankle_fraction: must lie in (0, 1), got {heel_frac}")
    foot = segs["foot"]
    heel_back = heel_frac * foot["length"]
    v = {"g": g}
    t = segs["torso"]
    v.update(m_torso=t["mass"], c_torso=t["com"], Ixx_torso=t["I"][0], Iyy_torso=t["I"][1],
             Izz_torso=t["I"][2])
    v["hip_half_width"] = 0.5 * _number(geo, "hip_width_fraction", "geometry") * H
    for name in ("thigh", "shank"):
        s = segs[name]
        v.update({f"m_{name}": s["mass"], f"l_{name}": s["length"], f"c_{name}": s["com"],
                  f"Ixx_{name}": s["I"][0], f"Iyy_{name}": s["I"][1], f"Izz_{name}": s["I"][2]})
    v.update(m_foot=foot["mass"], foot_com_y=foot["com"] - heel_back, foot_com_z=-0.5 * ankle_h,
             Ixx_foot=foot["I"][0], Iyy_foot=foot["I"][1], Izz_foot=foot["I"][2])
    v.update(ankle_height=ankle_h, heel_back=heel_back, toe_front=foot["length"] - heel_back,
             toe_half_width=0.5 * foot_w)
    assert tuple(v) == PARAMETER_NAMES
    return BipedParameters(values=v, height_m=H, mass_kg=M, data=data)


def load_parameters(path: str | Path | None = None) -> BipedParameters:
    """Load and validate a model data file (the packaged default when ``path`` is None).

    Parameters
    ----------
    path : str or Path, optional
        A JSON data file (see the module docstring); default :func:`default_data_path`.

    Returns
    -------
    BipedParameters
        The SI parameters.

    Raises
    ------
    ModelDataError
        If the file is missing, is not valid JSON, lacks a field or holds an impossible value.

    Examples
    --------
    >>> from walkbmi.model import load_parameters
    >>> params = load_parameters()
    >>> len(params.values), params.values["g"]
    (29, 9.81)
    """
    path = Path(path) if path is not None else default_data_path()
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelDataError(f"data file not found: {path}") from None
    except json.JSONDecodeError as exc:
        raise ModelDataError(f"data file {path} is not valid JSON: {exc}") from None
    return parameters_from_data(data)
