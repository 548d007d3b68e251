"""Gait generation: multi-domain direct collocation (CasADi + IPOPT), guess, gait files.

:func:`make_gait` runs the whole stage (collocation, polish to an exact periodic orbit,
re-simulation); :func:`load_gait` reads the packaged default gait (:func:`default_gait_path`) or
one written by ``walkbmi gait``.
"""
from walkbmi.gait.gaitfile import Gait, GaitFileError, default_gait_path, load_gait, save_gait
from walkbmi.gait.generate import GaitVerificationError, make_gait, verify_exact
from walkbmi.gait.nlp import GaitOptions, GaitSolution, GaitSolveError, solve_gait
from walkbmi.gait.verify import input_interpolant, verify_gait

__all__ = ["Gait", "GaitFileError", "GaitOptions", "GaitSolution", "GaitSolveError",
           "GaitVerificationError", "default_gait_path", "input_interpolant", "load_gait",
           "make_gait", "save_gait", "solve_gait", "verify_exact", "verify_gait"]
