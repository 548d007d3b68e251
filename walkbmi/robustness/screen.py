"""The admissibility screen of the BMI: does a controller keep the ground's limits under small
random perturbations?

ρ(A(ξ)) < 1 is a statement about the linearized map; a step of the BMI that lowers ρ can still
make the walk pull on the ground at the first perturbation (it did, before this screen: the
designed ξ* pulled with -66 N where ξ⁰ pushed). The screen walks ``n`` fixed random starts
(the basin study's distribution, :func:`walkbmi.robustness.perturbed_start`, at one amplitude)
for ``steps`` steps with unilateral contacts, and returns the fraction that walk every step
admissibly. :func:`walkbmi.bmi.run_bmi` accepts an iterate only if this rate does not drop below
the current iterate's (common random numbers: the same starts for every iterate).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walkbmi.robustness.sampler import perturbed_start, sample_rng
from walkbmi.validation import orbit_start

#: the screen's defaults: starts, amplitude (rad), steps per walk, seed
SCREEN_DEFAULTS = {"n": 16, "amplitude": 0.001, "steps": 5, "seed": 1}


@dataclass
class AdmissibilityScreen:
    """``screen(xi) -> float``: the admissible success rate of ``n`` fixed perturbed walks.

    Parameters
    ----------
    orbit : walkbmi.poincare.Orbit
        The orbit (closed loop, fixed point).
    n : int
        Random starts.
    amplitude : float
        Their perturbation amplitude (rad; rates ``RATE_FACTOR`` times it, as in the basin).
    steps : int
        Steps each walk must complete admissibly.
    seed : int
        Seed of the starts (:func:`walkbmi.robustness.sample_rng`).
    rollout : walkbmi.control.Rollout, optional
        The compiled rollout to reuse.

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.robustness.screen import AdmissibilityScreen
    >>> screen = AdmissibilityScreen(orbit, n=2, amplitude=0.001, steps=1)
    >>> len(screen.starts), 0.0 <= screen(xi0()) <= 1.0
    (2, True)
    """

    orbit: object
    n: int = SCREEN_DEFAULTS["n"]
    amplitude: float = SCREEN_DEFAULTS["amplitude"]
    steps: int = SCREEN_DEFAULTS["steps"]
    seed: int = SCREEN_DEFAULTS["seed"]
    rollout: object = field(default=None, repr=False)

    def __post_init__(self):
        from walkbmi.control.rollout import Rollout

        if self.n < 1 or self.steps < 1:
            raise ValueError(f"the screen needs n >= 1 and steps >= 1, got n={self.n}, "
                             f"steps={self.steps}")
        if not (np.isfinite(self.amplitude) and self.amplitude > 0):
            raise ValueError(f"the screen's amplitude must be finite and > 0, got "
                             f"{self.amplitude}")
        hybrid = self.orbit.closed_loop.hybrid
        x_start = orbit_start(self.orbit)
        self.starts = [perturbed_start(hybrid, x_start, self.amplitude,
                                       sample_rng(self.seed, self.amplitude, i))
                       for i in range(self.n)]
        if self.rollout is None:
            self.rollout = Rollout(self.orbit.closed_loop)

    def outcomes(self, xi) -> list:
        """Each start's walk under ``xi``: ``(status, reason)``.

        Parameters
        ----------
        xi : ndarray, shape (275,)

        Returns
        -------
        list of (str, str)

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> from walkbmi.robustness.screen import AdmissibilityScreen
        >>> screen = AdmissibilityScreen(orbit, n=1, steps=1)
        >>> [status for status, _ in screen.outcomes(xi0())]
        ['completed']
        """
        from walkbmi.robustness.runner import lost_robot_errors

        out = []
        for x0 in self.starts:
            try:
                traj = self.rollout.simulate(x0, xi, self.steps)
                out.append((traj.status, traj.reason))
            except lost_robot_errors() as exc:  # the controller lost the robot: a fall
                out.append(("fell", f"{type(exc).__name__}: {exc}"))
        return out

    def section_errors(self, xi) -> np.ndarray:
        """The section error ``sigma(x_0) - sigma(x*)`` of each start's first toe strike.

        These are the errors the BMI's certified ellipsoid should contain
        (:func:`walkbmi.bmi.run_bmi`'s ``design_errors``): the perturbation at the step's
        start carried through its heel-roll phase under ``xi``.

        Parameters
        ----------
        xi : ndarray, shape (275,)

        Returns
        -------
        ndarray, shape (21, n)

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> from walkbmi.robustness.screen import AdmissibilityScreen
        >>> AdmissibilityScreen(orbit, n=2, steps=1).section_errors(xi0()).shape
        (21, 2)
        """
        from walkbmi.poincare import section

        z_star = section.to_coordinates(self.orbit.x_star)
        out = []
        for x0 in self.starts:
            first = []
            self.rollout.simulate(x0, xi, 1, check_admissibility=False,
                                  on_section=lambda _k, x: first.append(x))
            out.append(section.to_coordinates(first[0]) - z_star)
        return np.array(out).T

    def __call__(self, xi) -> float:
        """The fraction of the starts that walk ``steps`` steps admissibly under ``xi``."""
        return float(np.mean([status == "completed" for status, _ in self.outcomes(xi)]))

    def settings(self) -> dict:
        """The screen's settings, for the records.

        Returns
        -------
        dict
            ``n``, ``amplitude``, ``steps``, ``seed``.

        Examples
        --------
        >>> from walkbmi.robustness.screen import AdmissibilityScreen
        >>> AdmissibilityScreen(orbit, n=1, steps=1).settings()
        {'n': 1, 'amplitude': 0.001, 'steps': 1, 'seed': 1}
        """
        return {"n": self.n, "amplitude": self.amplitude, "steps": self.steps,
                "seed": self.seed}
