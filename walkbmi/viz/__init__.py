"""Figures and the replay: stick figures (``stick``), one phase-colour scheme (``style``), the
paper's Fig. 2 phase portraits and the Poincare distance decay (``portraits``), figures of the
model, gait and BMI run (``figures``), the repository's reference figures (``reference``), and
the Meshcat replay written as offline HTML (``replay``, from the scene tree of ``scene`` and
the server-less page of ``page``)."""
from walkbmi.viz.figures import bmi_history_figure, gait_figure, model_figure, save_figure
from walkbmi.viz.page import StaticWindow, with_caption, write_page
from walkbmi.viz.reference import admissibility_note, write_reference_figures
from walkbmi.viz.replay import load_replay, replay_html, write_html
from walkbmi.viz.scene import animation, body_paths, build_scene, joint_transforms, set_camera

# TODO(issue 11): add the public names of portraits.py, stick.py and style.py once their
# docstrings pass: phase_portraits, decay_plot, skeleton, standing_configuration (no numpydoc
# sections yet); draw, draw_side and style's phase_spans, offset_spans, shade_phases,
# mark_impacts, phase_legend, joined_segments, plot_per_phase (their examples do not import
# what they use, and the test runs examples in a shared namespace, not the module's globals).
__all__ = ["StaticWindow", "admissibility_note", "animation", "bmi_history_figure",
           "body_paths", "build_scene", "gait_figure", "joint_transforms", "load_replay",
           "model_figure", "replay_html", "save_figure", "set_camera", "with_caption",
           "write_html", "write_page", "write_reference_figures"]
