"""Virtual-constraint controllers: phasing variable, desired evolution, xi packing, Gamma_i,
the closed loop and its fast rollout."""
from walkbmi.control.desired import (DesiredEvolution, PiecewiseChebyshev, fit_desired,
                                     fit_piecewise)
from walkbmi.control.params import N_XI, XiError, check_xi, pack, phase_slices, unpack, xi0
from walkbmi.control.pieces import PhasePieces
from walkbmi.control.phasing import theta, theta_rate
from walkbmi.control.rollout import Rollout
from walkbmi.control.virtual import ClosedLoop, GainSettings, SingularDecouplingError
from walkbmi.control.xifile import (default_bmi_history_path, default_xi_path, load_xi,
                                    orbit_fingerprint, save_xi, xi_metadata)

__all__ = ["ClosedLoop", "DesiredEvolution", "GainSettings", "N_XI", "PhasePieces",
           "PiecewiseChebyshev", "Rollout", "SingularDecouplingError", "XiError", "check_xi",
           "default_bmi_history_path", "default_xi_path", "fit_desired", "fit_piecewise",
           "load_xi", "orbit_fingerprint", "pack", "phase_slices", "save_xi", "theta",
           "theta_rate", "unpack", "xi0", "xi_metadata"]
