"""Figures and the replay: stick figures (``stick``), admissibility (``admissibility``: an
impulse's CoP in the foot, the margins along a step), one phase-colour scheme (``style``), the
paper's Fig. 2 phase portraits and the Poincare distance decay (``portraits``), figures of the
model, gait and BMI run (``figures``), the BMI's design for the ground (``design``), the
repository's reference figures (``reference``), and
the Meshcat replay written as offline HTML (``replay``, from the scene tree of ``scene`` and
the server-less page of ``page``)."""
from walkbmi.viz.admissibility import (draw_impulse_support, inset_triangle, margin_series,
                                       margins_figure)
from walkbmi.viz.design import binding_rows, binding_rows_figure, screen_history_figure
from walkbmi.viz.figures import bmi_history_figure, gait_figure, model_figure, save_figure
from walkbmi.viz.page import StaticWindow, with_caption, write_page
from walkbmi.viz.reference import admissibility_note, write_reference_figures
from walkbmi.viz.replay import load_replay, replay_html, write_html
from walkbmi.viz.robustness import robustness_figure
from walkbmi.viz.scene import animation, body_paths, build_scene, joint_transforms, set_camera

from walkbmi.viz.portraits import decay_plot, phase_portraits
from walkbmi.viz.stick import draw, draw_side, skeleton, standing_configuration
from walkbmi.viz.style import (joined_segments, mark_impacts, offset_spans, phase_legend,
                               phase_spans, plot_per_phase, shade_phases)

__all__ = ["StaticWindow", "admissibility_note", "animation", "binding_rows",
           "binding_rows_figure", "bmi_history_figure", "body_paths", "build_scene",
           "decay_plot", "draw", "draw_impulse_support", "draw_side", "gait_figure",
           "inset_triangle", "joined_segments", "joint_transforms", "load_replay",
           "mark_impacts", "margin_series", "margins_figure", "model_figure", "offset_spans",
           "phase_legend", "phase_portraits", "phase_spans", "plot_per_phase", "replay_html",
           "robustness_figure", "save_figure", "screen_history_figure", "set_camera",
           "shade_phases",
           "skeleton", "standing_configuration", "with_caption", "write_html", "write_page",
           "write_reference_figures"]
