"""Virtual-constraint controllers: phasing variable, desired evolution, xi packing, Gamma_i."""
from walkbmi.control.desired import (DesiredEvolution, PiecewiseChebyshev, fit_desired,
                                     fit_piecewise)
from walkbmi.control.params import N_XI, XiError, check_xi, pack, phase_slices, unpack, xi0
from walkbmi.control.phasing import theta, theta_rate

# TODO(issue 11): after the merge add the closed loop and its files (ClosedLoop, GainSettings
# from virtual.py; the rollout; load_xi, save_xi, default_xi_path from xifile.py; and, unless
# they move to the Poincare layer, Orbit, build_orbit, load_orbit from orbit.py).
__all__ = ["DesiredEvolution", "N_XI", "PiecewiseChebyshev", "XiError", "check_xi",
           "fit_desired", "fit_piecewise", "pack", "phase_slices", "theta", "theta_rate",
           "unpack", "xi0"]
