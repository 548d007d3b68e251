"""The iterative BMI algorithm (paper Section IV-B, C): BMI steps on SDPs, iteration, Theorem 1.

:func:`run_bmi` iterates :func:`bmi_step` from xi0 until the true spectral radius of the
Poincare map's Jacobian is below the target; :func:`theorem1_check` tests the final Jacobian
against the convex hull of the predicted ones. :data:`BMI_DEFAULTS` holds every default.
With ``objective="hinf"`` or ``"h2"`` it iterates :func:`robust_step` instead, lowering the
H-infinity or H2 norm (:func:`hinf_norm`, :func:`h2_norm`) from the ground heights of the heel
strikes to the section error (:mod:`walkbmi.bmi.robust`).
"""
from walkbmi.bmi.conditioning import conditioning, gain_deviation, relative_gains
from walkbmi.bmi.iteration import BMIHistory, run_bmi, theorem1_check
from walkbmi.bmi.norms import frequency_gain, h2_norm, hinf_norm
from walkbmi.bmi.robust import (OBJECTIVES, RobustStepResult, certified_bound, certify,
                                check_objective, h2_certificate, hinf_certificate, performance_matrix,
                                robust_step)
from walkbmi.bmi.settings import BMI_DEFAULTS, BMISettings
from walkbmi.bmi.step import BMIError, StepResult, balance, bmi_step, lyapunov_lmi, lyapunov_W

__all__ = ["BMIError", "BMIHistory", "BMISettings", "BMI_DEFAULTS", "OBJECTIVES",
           "RobustStepResult", "StepResult", "balance", "bmi_step", "certified_bound",
           "certify",
           "check_objective", "conditioning", "frequency_gain", "gain_deviation", "h2_certificate",
           "h2_norm",
           "hinf_certificate", "hinf_norm", "lyapunov_W", "lyapunov_lmi", "performance_matrix",
           "relative_gains", "robust_step", "run_bmi", "theorem1_check"]
