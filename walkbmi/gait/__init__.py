"""Gait generation: multi-domain direct collocation (CasADi + IPOPT), guess, gait files.

:func:`make_gait` runs the whole stage (collocation, polish to an exact periodic orbit,
re-simulation); :func:`load_gait` reads the packaged default gait (:func:`default_gait_path`) or
one written by ``walkbmi gait``.
"""
from walkbmi.gait.gaitfile import Gait, GaitFileError, default_gait_path, load_gait, save_gait
from walkbmi.gait.generate import GaitVerificationError, make_gait, verify_exact
from walkbmi.gait.guess import guess_from_gait
from walkbmi.gait.human import HumanTargets, gait_kinematics, human_like_options
from walkbmi.gait.nlp import GaitNLP, GaitOptions, GaitSolution, GaitSolveError, solve_gait
from walkbmi.gait.normative import (NormativeDataError, compare as compare_with_normative,
                                    default_normative_path, load_normative, normative_at)
from walkbmi.gait.verify import input_interpolant, verify_gait

__all__ = ["Gait", "GaitFileError", "GaitNLP", "GaitOptions", "GaitSolution", "GaitSolveError",
           "GaitVerificationError", "HumanTargets", "NormativeDataError",
           "compare_with_normative", "default_gait_path", "default_normative_path",
           "gait_kinematics", "guess_from_gait", "human_like_options", "input_interpolant",
           "load_gait", "load_normative", "make_gait", "normative_at", "save_gait",
           "solve_gait", "verify_exact", "verify_gait"]
