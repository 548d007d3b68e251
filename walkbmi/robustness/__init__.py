"""Robustness studies of the closed loop (a Monte Carlo basin of attraction, uneven ground,
pushes), as a map over independent samples, serially or on Dask.

A :class:`Study` (settings, checked before any work) lists its :class:`Sample` tasks; each
sample's random start (:func:`perturbed_start`, from its own generator :func:`sample_rng`) is
shared by both controllers; :func:`run_sample` walks one with the compiled rollout and
classifies it (:func:`outcome`); :func:`run_study` maps it over the samples not yet in the
Parquet rows file (resumable), one after the other (:func:`serial_map`) or as Dask tasks on a
local cluster or an existing scheduler (:class:`DaskMap`, :func:`choose_executor`; each worker
builds the context once from a :class:`ContextSpec`); :func:`summarize` turns the rows into success fractions with
Wilson intervals and basin radii. ``walkbmi robustness`` is the stage.
:class:`AdmissibilityScreen` is a small fixed sample of the same distribution that the BMI
(:func:`walkbmi.bmi.run_bmi`) uses to refuse iterates that make the walk less admissible.

Contacts are unilateral by default (``Study(bilateral=False)``): the first violation of an
admissibility condition of :mod:`walkbmi.hybrid.admissibility` (a contact that would pull, slip
or tip, an inadmissible impact impulse) ends the walk, and the sample is ``inadmissible`` with
that condition as its failure. ``Study(bilateral=True)`` (``walkbmi robustness --bilateral``)
holds the contacts and records the violations instead: the sample is still ``inadmissible``,
and the summary adds the walks that converged with the violations ignored. The contact model is
part of the study's fingerprint, and every summary says which one it used
(:data:`CONTACT_MODELS`).
"""
from walkbmi.robustness.distributed import (ContextSpec, DaskMap, Executor, choose_executor,
                                            context_for)
from walkbmi.robustness.runner import (StudyContext, outcome, read_rows, run_sample, run_study,
                                       serial_map, write_rows)
from walkbmi.robustness.screen import SCREEN_DEFAULTS, AdmissibilityScreen
from walkbmi.robustness.sampler import (SamplingError, admissible_rates, perturbed_start,
                                        push_disturbance, sample_rng, terrain_disturbance)
from walkbmi.robustness.study import (CONTACT_MODELS, DEFAULT_AMPLITUDES, KINDS, Sample,
                                      Study, StudyError, StudyKind, parse_amplitudes)
from walkbmi.robustness.summary import basin_radius, summarize, wilson_interval

__all__ = ["KINDS", "StudyKind", "AdmissibilityScreen", "CONTACT_MODELS", "ContextSpec", "DaskMap", "Executor",
           "SCREEN_DEFAULTS", "DEFAULT_AMPLITUDES", "Sample", "SamplingError", "Study",
           "StudyContext", "StudyError", "admissible_rates", "basin_radius", "choose_executor",
           "context_for",
           "outcome", "parse_amplitudes", "perturbed_start", "push_disturbance",
           "terrain_disturbance", "read_rows", "run_sample",
           "run_study", "sample_rng", "serial_map", "summarize", "wilson_interval",
           "write_rows"]
