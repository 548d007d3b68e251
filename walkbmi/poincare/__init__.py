"""Poincare map on the toe-strike section S_{1->2}, its Jacobian A(xi) and sensitivity.

:func:`load_orbit` reads the packaged invariant orbit (:func:`default_orbit_path`) of the
closed loop; :func:`build_orbit` makes one from a gait.
"""
from walkbmi.poincare.orbit import (Orbit, OrbitError, build_orbit, default_orbit_path,
                                    fd_section_jacobian, fixed_point, invariance_error,
                                    load_orbit, save_orbit)

# TODO(issue 11): export, once their rewrite is merged and documented, PoincareJacobian
# (variational.py), Sensitivity (sensitivity.py), poincare_map (map.py) and the section
# helpers (section.py: to_coordinates, from_coordinates, DIM, ...).
__all__ = ["Orbit", "OrbitError", "build_orbit", "default_orbit_path", "fd_section_jacobian",
           "fixed_point", "invariance_error", "load_orbit", "save_orbit"]
