"""The multi-domain hybrid model: domains, guards, impact maps, relabeling and the simulator."""
from walkbmi.hybrid.domains import (Domain, PhaseStateError, SingularConstraintError,
                                    walking_domains)
from walkbmi.hybrid.impacts import impact, mirror_matrix, relabel
from walkbmi.hybrid.simulator import (ControllerError, HybridModel, Trajectory, pd_controller,
                                      place_on_ground, project_velocity)

__all__ = ["ControllerError", "Domain", "HybridModel", "PhaseStateError",
           "SingularConstraintError", "Trajectory", "impact", "mirror_matrix", "pd_controller",
           "place_on_ground", "project_velocity", "relabel", "walking_domains"]
