"""URDF export of the biped, from the same kinematic tree as the derivation.

The six floating-base coordinates become a chain of massless links joined by prismatic x, y, z
and revolute z (yaw), y (roll), x (pitch) joints from a fixed ``world`` link, so any URDF tool
(Pinocchio, RViz, PyBullet) sees exactly walkbmi's coordinates. The foot points are massless
links on fixed joints, named like the points (``st_h``, ``sw_lt``, ...).
"""
from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

from walkbmi.model import kinematics
from walkbmi.model.anthropometry import BipedParameters

_LIMIT = '<limit effort="1000" velocity="100" lower="-1e3" upper="1e3"/>'


def _xyz(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _link(name, mass=0.0, com=(0, 0, 0), inertia=(0, 0, 0)) -> str:
    if mass == 0:
        return f"  <link name={quoteattr(name)}/>"
    ixx, iyy, izz = (float(i) for i in inertia)
    return (f"  <link name={quoteattr(name)}>\n"
            f"    <inertial>\n      <origin xyz=\"{_xyz(com)}\" rpy=\"0 0 0\"/>\n"
            f"      <mass value=\"{float(mass)!r}\"/>\n"
            f"      <inertia ixx=\"{ixx!r}\" ixy=\"0\" ixz=\"0\" iyy=\"{iyy!r}\" iyz=\"0\" "
            f"izz=\"{izz!r}\"/>\n    </inertial>\n  </link>")


def urdf_string(params: BipedParameters) -> str:
    """The URDF document for ``params`` (SI units, z up, y forward).

    Parameters
    ----------
    params : BipedParameters
        Model parameters.

    Returns
    -------
    str
        The XML text.

    Examples
    --------
    >>> from walkbmi.model.urdf import urdf_string
    >>> text = urdf_string(model.params)
    >>> text.count("<joint "), text.count('type="fixed"')  # 14 coordinates, 6 foot points
    (20, 6)
    """
    p = params.values
    parts = ['<?xml version="1.0"?>', '<robot name="walkbmi_biped">', _link("world")]
    for b in kinematics.bodies(p):
        parts.append(_link(b.name, b.mass, b.com, b.inertia))
        j = b.joint
        axis = _xyz(kinematics.AXES[j.axis])
        parts.append(
            f"  <joint name={quoteattr(j.name)} type=\"{j.kind}\">\n"
            f"    <parent link={quoteattr(b.parent or 'world')}/>\n"
            f"    <child link={quoteattr(b.name)}/>\n"
            f"    <origin xyz=\"{_xyz(b.offset)}\" rpy=\"0 0 0\"/>\n"
            f"    <axis xyz=\"{axis}\"/>\n    {_LIMIT}\n  </joint>")
    for pt in kinematics.points(p):
        parts.append(_link(pt.name))
        parts.append(
            f"  <joint name={quoteattr(pt.name + '_fixed')} type=\"fixed\">\n"
            f"    <parent link={quoteattr(pt.body)}/>\n    <child link={quoteattr(pt.name)}/>\n"
            f"    <origin xyz=\"{_xyz(pt.position)}\" rpy=\"0 0 0\"/>\n  </joint>")
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_urdf(params: BipedParameters, path: str | Path) -> Path:
    """Write the URDF of the biped, whose joints are exactly walkbmi's coordinates.

    Parameters
    ----------
    params : BipedParameters
        Model parameters.
    path : str or Path
        File to write (parent folders are created).

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.model import write_urdf
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = write_urdf(model.params, Path(tmp) / "biped.urdf")
    ...     path.read_text().startswith('<?xml version="1.0"?>')
    True
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(urdf_string(params))
    return path
