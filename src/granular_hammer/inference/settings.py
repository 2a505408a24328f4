"""Sampler settings and what follows from them: the targets of the verdict and of
``draws="auto"``, the one-blow solver, the model a fit samples, the chain method.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import jax

from granular_hammer import choices
from granular_hammer.inference.model import Priors, bound_model
from granular_hammer.inference.problem import ModelName, Problem

R_HAT_TARGET = 1.01
"""A converged run has R-hat at most this for every judged variable ..."""
ESS_TARGET = 400
"""... and bulk and tail ESS at least this: the verdict's rule
(:meth:`~granular_hammer.inference.posterior.Diagnostics.ok`), and the rule that
``draws="auto"`` draws until."""


@dataclass
class InferenceSettings:
    """Sampler settings (see ``granular-hammer infer --help``)."""

    chains: int = choices.SAMPLING["infer"].chains
    # 150 warm-up iterations in phases of 30, 50 and 70 (sampling.PHASE_FRACTIONS):
    # the fewest leapfrog steps to converged of the lengths tried (design notes)
    warmup: int = choices.SAMPLING["infer"].warmup
    # per chain; "auto": until the targets below hold
    draws: int | Literal["auto"] = choices.SAMPLING["infer"].draws
    max_draws: int = choices.MAX_DRAWS  # per chain, the cap of draws="auto"
    # auto: importance sampling at the Laplace approximation where draws="auto" and its
    # checks hold (Pareto k-hat, ESS), NUTS otherwise; nuts: always NUTS; importance:
    # importance sampling first whatever the draws (inference.importance)
    sampler: Literal["auto", "nuts", "importance"] = "auto"
    ess_target: int = ESS_TARGET  # draws="auto": bulk and tail ESS of every judged variable
    seed: int = choices.SAMPLING["infer"].seed
    model: ModelName = "auto"  # how the law is chosen per experiment (problem.MODELS)
    hierarchical: bool = True
    # parameterisation of the hierarchy (the same model): auto (data-centred where the
    # series agree within their precision, see choose_parameterisation), data-centred,
    # classic (K_z centred, K_v non-centred)
    hierarchy: Literal["auto", "data-centred", "classic"] = "auto"
    lambda_mode: Literal["janssen", "free"] = "janssen"
    # shared: one population K_z for every experiment (the paper's premise); per-law:
    # the Janssen-law experiments scatter around their own K_z_janssen (model.py)
    friction_population: Literal["shared", "per-law"] = "shared"
    solver: str = "auto"  # auto (closed form where it exists, else quadrature), closed_form,
    # quadrature (the closed form's solution in integral form, every law), diffrax
    law: str = "lateral"  # friction law of the experiments without the Janssen-like law
    dense_mass: bool = True
    adapt_mass: bool = True  # in coordinates whitened by the Laplace covariance
    target_accept: float = choices.TARGET_ACCEPT
    # A fit with divergences at target_accept is sampled once more, from the same start,
    # at this target (smaller steps), and keeps those draws; the notes say so. None, or
    # not above target_accept: never. It removed most divergences of the DEM refits; it
    # is no cure for a funnel (the docs' design notes give the measurements).
    retry_target_accept: float | None = choices.RETRY_TARGET_ACCEPT
    progress_bar: bool = True
    chain_method: str = "parallel"  # vectorized where there are fewer devices than chains
    noise: Literal["measurement", "process"] = "process"
    include_weight: bool = False  # add the weight m g of impactor and hammer (physics)
    # the per-observation log-likelihood at every draw (all: compare's PSIS-LOO) or at
    # the posterior predictive's draws only (predictive: what posterior.nc keeps, and
    # a quarter of the filter passes; infer's command line)
    pointwise_draws: Literal["all", "predictive"] = "all"


def solver_for(settings: InferenceSettings, problem: Problem | None = None) -> str:
    """The one-blow solver of a fit: ``settings.solver``, where ``auto`` is the closed
    form unless some experiment's law has none (the power law: its solution in
    integral form, by quadrature)."""
    if settings.solver != "auto":
        if settings.solver == "closed_form" and problem is not None and not problem.closed_form:
            raise ValueError(f"the {problem.open_law} law has no closed form: use --solver "
                             "quadrature, diffrax or auto")
        return settings.solver
    return "closed_form" if problem is None else problem.solver


def model_of(settings: InferenceSettings, priors: Priors, problem: Problem | None = None):
    return bound_model(priors, "partial" if settings.hierarchical else "complete",
                       settings.lambda_mode,
                       solver_for(settings, problem), settings.noise, True,
                       settings.include_weight, settings.friction_population)


def effective_chain_method(settings: InferenceSettings) -> str:
    """``settings.chain_method``, except that "parallel" needs a device per chain and
    becomes "vectorized" without them (on CPU, ``numpyro.set_host_device_count(n)``
    before JAX starts gives n; :func:`granular_hammer.devices.use_host_devices` does
    it for the command line)."""
    if settings.chain_method == "parallel" and jax.local_device_count() < settings.chains:
        return "vectorized"
    return settings.chain_method


__all__ = ["ESS_TARGET", "R_HAT_TARGET", "InferenceSettings", "effective_chain_method", "model_of",
           "solver_for"]
