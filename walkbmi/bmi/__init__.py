"""The iterative BMI algorithm (paper Section IV-B, C): BMI steps on SDPs, iteration, Theorem 1.

:func:`run_bmi` iterates :func:`bmi_step` from xi0 until the true spectral radius of the
Poincare map's Jacobian is below the target; :func:`theorem1_check` tests the final Jacobian
against the convex hull of the predicted ones. :data:`BMI_DEFAULTS` holds every default.
"""
from walkbmi.bmi.conditioning import conditioning, gain_deviation, relative_gains
from walkbmi.bmi.iteration import BMIHistory, run_bmi, theorem1_check
from walkbmi.bmi.settings import BMI_DEFAULTS, BMISettings
from walkbmi.bmi.step import BMIError, StepResult, balance, bmi_step, lyapunov_W

__all__ = ["BMIError", "BMIHistory", "BMISettings", "BMI_DEFAULTS", "StepResult", "balance",
           "bmi_step", "conditioning", "gain_deviation", "lyapunov_W", "relative_gains",
           "run_bmi", "theorem1_check"]
