"""The biped model: anthropometric data, symbolic derivation, generated code, numeric model."""
from walkbmi.model.anthropometry import BipedParameters, ModelDataError, load_parameters
from walkbmi.model.numeric import BipedModel, StaleModelError

__all__ = ["BipedModel", "BipedParameters", "ModelDataError", "StaleModelError",
           "load_parameters"]
