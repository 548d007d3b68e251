"""Poincare map on the toe-strike section S_{1->2}, its Jacobian A(xi) and sensitivity.

:func:`load_orbit` reads the packaged invariant orbit (:func:`default_orbit_path`) of the
closed loop; :func:`build_orbit` makes one from a gait. :func:`poincare_map` is P(x, xi),
:class:`PoincareJacobian` its Jacobian A(xi) by variational equations and
:class:`Sensitivity` A-bar(xi) = dA/dxi, :func:`rollout_step` P by the compiled rollout (the
orbit's invariance and finite-difference checks); the section's 21 coordinates are in
:mod:`walkbmi.poincare.section`. :class:`ContactLinearization` gives every admissibility
condition along one step to first order in the section error (and its xi-derivative).
"""
from walkbmi.poincare.contact import ContactLinearization, ContactRows
from walkbmi.poincare.map import closed_loop_flow, poincare_map
from walkbmi.poincare.orbit import (Orbit, OrbitError, build_orbit, default_orbit_path,
                                    fd_check, fd_section_jacobian, fixed_point,
                                    invariance_error, load_orbit, richardson_section_jacobian,
                                    rollout_step, save_orbit, section_step_map)
from walkbmi.poincare.section import (SectionError, check_on_section, from_coordinates,
                                      tangent_basis, to_coordinates)
from walkbmi.poincare.sensitivity import Sensitivity, gain_derivatives
from walkbmi.poincare.variational import Linearization, PoincareJacobian, closed_loop_factors

__all__ = ["ContactLinearization", "ContactRows", "Linearization", "Orbit", "OrbitError",
           "PoincareJacobian", "SectionError", "Sensitivity", "build_orbit", "check_on_section",
           "closed_loop_factors", "closed_loop_flow", "default_orbit_path", "fd_check",
           "fd_section_jacobian", "fixed_point", "from_coordinates", "gain_derivatives",
           "invariance_error", "load_orbit", "poincare_map", "richardson_section_jacobian",
           "rollout_step", "save_orbit", "section_step_map", "tangent_basis",
           "to_coordinates"]
