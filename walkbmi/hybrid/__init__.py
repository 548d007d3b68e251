"""The multi-domain hybrid model: domains, guards, impact maps, relabeling and the simulator."""
from walkbmi.hybrid.admissibility import Limits, Violation, check_segment
from walkbmi.hybrid.cycle import Event, Segment, Trajectory, walk
from walkbmi.hybrid.disturbance import (Disturbance, DisturbanceError, Push, PushEvent,
                                        apply_push, fall_offsets, push_violations)
from walkbmi.hybrid.domains import (Domain, PhaseStateError, SingularConstraintError,
                                    walking_domains)
from walkbmi.hybrid.guards import (FallMargins, Guard, fall_margins, heel_lift,
                                   hip_ahead_of_heel, swing_heel_strike, toe_strike)
from walkbmi.hybrid.impacts import (ImpactMap, ImpactResult, heel_strike_impact, impact,
                                    mirror_matrix, relabel, toe_strike_impact)
from walkbmi.hybrid.impulses import ImpulsiveWrench, impulsive_wrench
from walkbmi.hybrid.linearization import OpenLoopLinearization
from walkbmi.hybrid.simulator import (ControllerError, HybridModel, MissedGuardError,
                                      flow_to_guard, pd_controller, place_on_ground,
                                      project_velocity)
from walkbmi.hybrid.worldframe import world_configurations, world_segments

__all__ = ["ControllerError", "Disturbance", "DisturbanceError", "Domain", "Event", "Push",
           "PushEvent", "apply_push", "fall_offsets", "push_violations", "FallMargins", "Guard", "HybridModel",
           "ImpactMap", "ImpactResult", "ImpulsiveWrench", "Limits", "MissedGuardError",
           "OpenLoopLinearization", "PhaseStateError", "Segment",
           "SingularConstraintError", "Trajectory", "Violation", "check_segment",
           "fall_margins", "flow_to_guard", "heel_lift", "heel_strike_impact",
           "hip_ahead_of_heel", "impact", "impulsive_wrench", "mirror_matrix", "pd_controller",
           "place_on_ground",
           "project_velocity", "relabel", "swing_heel_strike", "toe_strike",
           "toe_strike_impact", "walk", "walking_domains", "world_configurations",
           "world_segments"]
