"""Fitting a campaign: :func:`infer` and its named result.

Float64 throughout: :func:`infer` calls :func:`granular_hammer.enable_float64`. A fit
is assembled from one module per job: :mod:`~granular_hammer.inference.settings`
(what the user chooses), :mod:`~granular_hammer.inference.start` (the prior's bulk),
:mod:`~granular_hammer.inference.potential` (the compiled model, cached),
:mod:`~granular_hammer.inference.mode` (the Laplace start),
:mod:`~granular_hammer.inference.hierarchy` (the parameterisation of the hierarchy),
:mod:`~granular_hammer.inference.mcmc` (the sampling loop); the sampler is
:mod:`~granular_hammer.inference.sampling`, the conversion to ArviZ, the summary and
the verdict :mod:`~granular_hammer.inference.posterior`. The names of those modules
that users call are re-exported here.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import pandas as pd

from granular_hammer.caches import clear_caches, relieve_memory_maps
from granular_hammer.data.schema import Dataset
from granular_hammer.inference.hierarchy import choose_parameterisation, series_centres
from granular_hammer.inference.mcmc import Fit, run_mcmc
from granular_hammer.inference.mode import LaplaceStart, laplace_start
from granular_hammer.inference.model import Priors
from granular_hammer.inference.potential import constrained
from granular_hammer.inference.problem import Problem, prepare
from granular_hammer.inference.settings import (
    ESS_TARGET,
    R_HAT_TARGET,
    InferenceSettings,
    effective_chain_method,
    solver_for,
)
from granular_hammer.inference.start import init_to_prior_bulk, unconstrained_start
from granular_hammer.precision import enable_float64


class FitResult(NamedTuple):
    """What :func:`infer` returns."""

    idata: object  # arviz.InferenceData: posterior, sample stats, observed data
    summary: pd.DataFrame  # one row per reported quantity (mean, sd, HDI, R-hat, ESS)
    diagnostics: object  # posterior.Diagnostics: the verdict and its figures
    problem: Problem  # the data as the fit saw it, with the notes of its choices


def infer(dataset: Dataset, settings: InferenceSettings = InferenceSettings(),
          priors: Priors = Priors()) -> FitResult:
    """Fit a data set: the posterior and its diagnostics (:class:`FitResult`, which
    unpacks as ``idata, summary, diagnostics, problem``)."""
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    relieve_memory_maps()  # a long session of fits: before XLA runs out of memory maps
    from granular_hammer.inference.posterior import (
        diagnose,
        summarize,
        to_inference_data,
        with_importance_ess,
    )

    problem = prepare(dataset, settings.model, settings.law)
    fit = run_mcmc(problem, settings, priors)
    problem = replace(problem, notes=tuple(problem.notes) + tuple(fit.notes))
    idata = to_inference_data(fit, problem, settings.seed, settings.pointwise_draws)
    table = with_importance_ess(summarize(idata), fit, problem)
    return FitResult(idata, table, diagnose(idata, table, priors.hard_bounds()), problem)


__all__ = ["ESS_TARGET", "R_HAT_TARGET", "Fit", "FitResult", "InferenceSettings",
           "LaplaceStart", "choose_parameterisation", "clear_caches", "constrained",
           "effective_chain_method", "infer", "init_to_prior_bulk", "laplace_start",
           "run_mcmc", "series_centres", "solver_for", "unconstrained_start"]
