"""The settings of the iterative BMI in one place: every default of :func:`walkbmi.bmi.iteration.run_bmi`,
:func:`walkbmi.bmi.step.bmi_step`, the ``bmi`` stage and ``walkbmi bmi`` reads
:data:`BMI_DEFAULTS`, the values with which ``walkbmi design`` made the packaged xi*.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BMISettings:
    """Settings of the BMI design (see :mod:`walkbmi.bmi.step` for the problem they enter).

    Parameters
    ----------
    rho_target : float
        Stop when the true spectral radius rho(A(xi)) is at most this.
    max_iterations : int
        Most accepted BMI iterations.
    w : float
        Weight of -gamma against the step size eta in the cost (19); must be positive.
    mu : float
        Weight of the feedback-gain penalty (:func:`walkbmi.bmi.conditioning.gain_deviation`);
        0 is the paper's cost.
    kappa : float or None
        Bound of the conditioning cones ``|dH E (H E)^-1|_F <= kappa``; None drops them.
    eta_max : float
        Initial trust region ``|dxi|^2 <= eta_max``.
    eta_cap : float
        Largest trust region the iteration may grow to.
    decoupling_every : int
        Stride over the Gauss nodes of the orbit for the conditioning cones.
    max_alternations : int
        Most W/dxi alternations of one BMI step.
    tol : float
        A step's alternation stops when its objective improves by less than this.
    delta : float
        Margin of the W-block: W certifies ``rho(Ahat) + delta``.
    margin : float
        Strictness margin of the LMI (20).
    admissibility_weight : float
        Weight of the admissibility term ``s / s_design`` in the cost (see
        :mod:`walkbmi.bmi.step`): 10 makes the certified admissible radius the step's first
        aim while it is short of the design radius.
    admissibility_rows : int
        The most-binding rows of :class:`walkbmi.poincare.ContactLinearization` kept as cones
        in each step (the others have room to spare at the step's start).
    objective : str
        What the BMI lowers: ``"rho"`` (the paper's spectral radius), ``"hinf"`` or ``"h2"``
        (the norm from the ground heights to the section error, :mod:`walkbmi.bmi.robust`).
    performance_weight : float
        ``c`` of the robust objectives' performance output ``y = c z`` (> 0).
    norm_slack : float
        Room of the H2 step's P-block (:func:`walkbmi.bmi.robust.h2_certificate`).
    robust_alternations : int
        Most P/dxi alternations of one robust step: each costs about 5 s on the packaged orbit
        (two SDPs, the dxi-block's most), and each lowered the certified H-infinity bound of
        the first step from xi0 by a tenth to a half; the next iteration goes on from the new
        iterate's true linearization.
    norm_tol : float
        A robust run stops when an accepted step lowers the true norm by less than this
        fraction.

    Examples
    --------
    >>> from walkbmi.bmi import BMI_DEFAULTS, BMISettings
    >>> BMI_DEFAULTS.rho_target, BMI_DEFAULTS.w, BMI_DEFAULTS.mu
    (0.75, 1000.0, 0.0001)
    >>> BMISettings(mu=0.0).mu  # the paper's cost
    0.0
    """

    rho_target: float = 0.75
    max_iterations: int = 8
    w: float = 1000.0
    mu: float = 1e-4
    kappa: float | None = 0.3
    eta_max: float = 16.0
    eta_cap: float = 64.0
    decoupling_every: int = 6
    max_alternations: int = 8
    # 2 (gamma gains < 2e-3): on the packaged orbit a step takes 2 alternations instead of 6,
    # 8 s instead of 24, and its rho differs by 1e-3 (0.9209 against 0.9196 in the first step)
    tol: float = 2.0
    delta: float = 1e-3
    margin: float = 1e-9
    admissibility_weight: float = 10.0
    admissibility_rows: int = 60
    objective: str = "rho"
    performance_weight: float = 1.0
    norm_slack: float = 0.1
    robust_alternations: int = 3
    norm_tol: float = 1e-3


#: the settings of the packaged design (``walkbmi design``)
BMI_DEFAULTS = BMISettings()
