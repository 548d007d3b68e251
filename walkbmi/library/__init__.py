"""The gait library: stabilized gaits across walking speeds, by continuation, on Dask.

:func:`run_library` makes it (``walkbmi library --speeds 0.5:1.4:0.1``); each speed gets its
gait, invariant orbit, rho(A(xi0)), BMI design xi*, basin and kinematics against normative
walking data (:mod:`walkbmi.gait.normative`), one row per speed.
"""
from walkbmi.library.build import (HUMAN_LIKE_EPS, LIBRARY_FIGURE, LIBRARY_ROWS,
                                   LIBRARY_SUMMARY, ROW_KEYS, LibrarySettings, design_task,
                                   gait_task, run_library, speed_folder)
from walkbmi.library.examples import example_paths, example_speeds
from walkbmi.library.speeds import (LibraryError, continuation_chains, continuation_plan,
                                    parse_speeds)
from walkbmi.library.stage import LIBRARY_STAGE, library_stage

__all__ = ["HUMAN_LIKE_EPS", "LIBRARY_FIGURE", "LIBRARY_ROWS", "LIBRARY_SUMMARY",
           "LIBRARY_STAGE", "ROW_KEYS", "LibraryError", "LibrarySettings",
           "continuation_chains", "continuation_plan", "design_task", "example_paths",
           "example_speeds", "gait_task", "library_stage", "parse_speeds", "run_library",
           "speed_folder"]
