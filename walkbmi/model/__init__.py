"""The biped model: anthropometric data, symbolic derivation, generated code, numeric model.

:class:`BipedModel` is the entry point (dynamics, contact kinematics, energy, CasADi
expressions); :func:`inverse_dynamics_function` is the cheap recursive Newton-Euler residual,
:func:`write_urdf` exports the same robot, and :func:`crosscheck` compares it with Pinocchio.
"""
from walkbmi.model.anthropometry import BipedParameters, ModelDataError, load_parameters
from walkbmi.model.crosscheck import crosscheck
from walkbmi.model.numeric import BipedModel, StaleModelError
from walkbmi.model.rnea import inverse_dynamics_function
from walkbmi.model.urdf import write_urdf

__all__ = ["BipedModel", "BipedParameters", "ModelDataError", "StaleModelError", "crosscheck",
           "inverse_dynamics_function", "load_parameters", "write_urdf"]
