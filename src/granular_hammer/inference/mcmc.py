"""The sampling loop: the hierarchy chosen, the Laplace start, NUTS until the
verdict's targets hold (``draws="auto"``), a retry at a higher acceptance target
after divergences, and the constrained draws (:class:`Fit`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from granular_hammer.inference import sampling, sites
from granular_hammer.inference.hierarchy import choose_parameterisation, no_pooling
from granular_hammer.inference.mode import laplace_start
from granular_hammer.inference.model import Priors, splits_friction
from granular_hammer.inference.potential import Potential, constrained, potential
from granular_hammer.inference.problem import Problem
from granular_hammer.inference.settings import (
    R_HAT_TARGET,
    InferenceSettings,
    effective_chain_method,
    model_of,
)

log = logging.getLogger(__name__)
"""The loop's progress (INFO): rounds of ``draws="auto"``, a retry after divergences."""


class Fit(NamedTuple):
    """A finished NUTS run: what :func:`to_inference_data` converts.

    ``samples``: every sample site and deterministic, leading axes ``(chain, draw)``;
    ``stats``: ``diverging``, ``num_steps``, ``accept_prob``, ``potential_energy``.
    """

    samples: dict
    stats: dict
    noise: str
    chain_method: str
    seconds: float
    warmup_num_steps: np.ndarray
    include_weight: bool
    notes: tuple  # what the run chose on the data's behalf (printed by infer)
    target_accept: float  # of the run whose draws these are
    divergences_before_retry: int  # of a first run that diverged (0: one run)
    path: str = "nuts"  # or "importance" (inference.importance): how the draws were made
    importance: dict | None = None  # its figures: pareto_k, ess (per judged quantity), ...


def run_mcmc(problem: Problem, settings: InferenceSettings, priors: Priors = Priors()) -> Fit:
    """NUTS from the Laplace start, in coordinates whitened by the Laplace covariance
    (:mod:`granular_hammer.inference.sampling`), and the constrained draws.

    Repeated fits of data of the same shape with the same settings reuse every
    compiled program (only the first pays for compilation)."""
    from granular_hammer.inference.sampling import SamplerConfig, run_nuts

    problem, separate, notes = sampled_problem(problem, settings, priors)
    model = model_of(settings, priors, problem)
    pot = potential(model, problem)
    start = laplace_start(problem, settings, priors, separate)
    if not start.converged:
        notes += ("the mode search did not converge (warm-up starts from the lowest point "
                  "found; check the verdict)",)
    chain_method = effective_chain_method(settings)
    auto = settings.draws == "auto"
    first = first_auto_draws(settings) if auto else int(settings.draws)
    chol = sampling.whitening_factor(start.covariance, jnp.linalg.cholesky)
    if uses_importance(settings):
        if not start.converged:
            notes += ("importance sampling skipped: the mode search did not converge; NUTS",)
        else:
            fit, learned, why = importance_fit(pot, problem, start, settings, chain_method,
                                               notes)
            if fit is not None:
                return fit
            notes += (f"importance sampling not accepted ({why}): NUTS instead"
                      + (", whitened by the importance draws' covariance" if learned is not None
                         else ""),)
            if learned is not None:
                chol = sampling.whitening_factor(learned, jnp.linalg.cholesky)

    def sample(target_accept):
        config = SamplerConfig(settings.warmup, first, target_accept,
                               dense_mass=settings.dense_mass, adapt_mass=settings.adapt_mass)
        more = until_converged(pot, problem, settings) if auto else None
        return run_nuts(pot.energy, problem, start.x, chol, config, settings.chains,
                        settings.seed, chain_method, progress=settings.progress_bar, more=more,
                        max_draws=settings.max_draws, value_and_grad=pot.value_and_grad)

    draws = sample(settings.target_accept)
    seconds, target_accept, before = draws.seconds, settings.target_accept, 0
    retry = settings.retry_target_accept
    divergent = int(np.sum(draws.diverging))
    if divergent and retry is not None and retry > settings.target_accept:
        if settings.progress_bar:
            log.info(f"  {divergent} divergences at target_accept {settings.target_accept:g}: "
                     f"sampling again at {retry:g}")
        first_try = (f"{divergent} of {draws.diverging.size} draws divergent at "
                     f"target_accept {settings.target_accept:g}")
        draws = sample(retry)
        seconds, target_accept, before = seconds + draws.seconds, retry, divergent
        notes += (f"{first_try}: sampled again from the same start at target_accept "
                  f"{retry:g}, {int(np.sum(draws.diverging))} of {draws.diverging.size} "
                  "divergent; the fit is the second run",)
    values = constrained(pot, problem, draws.x.reshape((-1, draws.x.shape[-1])))
    samples = {k: np.asarray(v).reshape(draws.x.shape[:2] + np.shape(v)[1:])
               for k, v in values.items()}
    stats = {"diverging": draws.diverging, "num_steps": draws.num_steps,
             "accept_prob": draws.accept_prob, "potential_energy": draws.potential_energy}
    return Fit(samples, stats, settings.noise, chain_method, seconds,
               draws.warmup_num_steps, settings.include_weight, notes, target_accept, before)


def sampled_problem(problem: Problem, settings: InferenceSettings, priors: Priors = Priors()):
    """``(problem, separate, notes)``: the problem as the sampler sees it, with the
    hierarchy's centring constants set or dropped (the model samples the data-centred
    form exactly when the problem carries them), the no-pooling fit's unconstrained
    values where it was run (the mode search starts there), and the note that says
    which parameterisation and why."""
    if not settings.hierarchical:
        return problem, None, ()
    separate = None
    if settings.hierarchy == "classic":
        problem = replace(problem, centre=None, centre_precision=None,
                          centre_slope=None, centre_log_ratio=None)
        use, why = "classic", "requested"
    elif problem.centre is not None:
        use, why = "data-centred", "centring constants given"
    else:
        centred, separate = no_pooling(problem, settings, priors)
        split = splits_friction(problem, settings.friction_population)
        use, why = choose_parameterisation(centred, settings.hierarchy,
                                           np.asarray(problem.confined) if split else None)
        if use == "data-centred":
            problem = centred
    return problem, separate, (f"hierarchy: {use} parameterisation ({why})",)


def uses_importance(settings: InferenceSettings) -> bool:
    """Whether a fit tries importance sampling first: ``sampler="importance"``, or
    ``"auto"`` with ``draws="auto"`` (a fixed number of draws asks for NUTS draws)."""
    return settings.sampler == "importance" or (settings.sampler == "auto"
                                                and settings.draws == "auto")


IMPORTANCE_DRAWS = 1000
"""Draws per chain of the importance resample where ``draws="auto"``."""


def importance_fit(pot: Potential, problem: Problem, start, settings: InferenceSettings,
                   chain_method: str, notes: tuple):
    """The importance path (:mod:`granular_hammer.inference.importance`): ``(fit,
    None, "")`` when accepted, else ``(None, covariance learned or None, why)``."""
    from granular_hammer.inference.importance import importance_sample, resample

    result = importance_sample(pot, problem, np.asarray(start.x), np.asarray(start.covariance),
                               settings.seed, settings.ess_target)
    if settings.progress_bar:
        log.info(f"  importance sampling: {result.rounds} round(s), {result.x.shape[0]} draws "
                 "in the last, "
                 f"Pareto k-hat {result.pareto_k:.2f}, min ESS {result.min_ess:.0f}, "
                 f"{result.seconds:.1f} s" + ("" if result.accepted else ": not accepted"))
    if not result.accepted:
        # what the rounds learned replaces the Laplace whitening only where PSIS trusts
        # the weights (k-hat < 0.7: the ESS fell short, not the weights). On 4 clean
        # tubes (2026-12-22) NUTS took 133 leapfrog steps per iteration whitened by the
        # Laplace covariance, 28-32 by the rounds' (k-hat 0.66), 133 by a round's at
        # k-hat 0.93
        from granular_hammer.inference.importance import PARETO_K_MAX

        learned = result.covariance if result.pareto_k < PARETO_K_MAX else None
        return None, learned, result.why
    per_chain = IMPORTANCE_DRAWS if settings.draws == "auto" else int(settings.draws)
    index = resample(result, settings.chains, per_chain, settings.seed)
    values = constrained(pot, problem, result.x[index.reshape(-1)])
    samples = {k: np.asarray(v).reshape(index.shape + np.shape(v)[1:])
               for k, v in values.items()}
    stats = {"diverging": np.zeros(index.shape, bool), "num_steps": np.zeros(index.shape, int),
             "accept_prob": np.full(index.shape, np.nan),
             "potential_energy": result.potential_energy[index]}
    figures = {"pareto_k": result.pareto_k, "ess": dict(result.ess), "rounds": result.rounds,
               "proposals": int(result.x.shape[0]),
               "weights_ess": float(1.0 / np.sum(result.weights**2))}
    notes = notes + (f"posterior by importance sampling at the Laplace approximation "
                     f"({result.rounds} round(s), {result.x.shape[0]} Student-t draws in the "
                     f"last): Pareto "
                     f"k-hat {result.pareto_k:.2f}, min ESS {result.min_ess:.0f}; the draws "
                     "are an importance resample",)
    fit = Fit(samples, stats, settings.noise, chain_method, result.seconds, np.zeros(0),
              settings.include_weight, notes, float("nan"), 0, "importance", figures)
    return fit, None, ""


def first_auto_draws(settings: InferenceSettings) -> int:
    """Draws per chain before the first convergence check of ``draws="auto"``: the
    ESS target over the chains at an efficiency of 2/3 (well-mixed NUTS draws of
    these posteriors reach 0.3-1 effective draws per draw)."""
    return max(50, math.ceil(1.5 * settings.ess_target / settings.chains))


JUDGED_PER_EXPERIMENT = (sites.K_V_EXPERIMENT, sites.K_Z_EXPERIMENT)
"""Per-experiment variables that the verdict judges besides the population ones
(:func:`~granular_hammer.inference.posterior.diagnose`); ``draws="auto"`` judges the same."""


def judged_draws(values: dict, chains: int) -> dict:
    """The variables that the verdict judges, from constrained draws ``(chain *
    draw, ...)``: the population-level ones
    (:func:`~granular_hammer.inference.sites.summary_head`) and each experiment's K_v
    and K_z, as ``(chain, draw)`` arrays, one per scalar."""
    out = {}
    for name in [*sites.summary_head(), *JUDGED_PER_EXPERIMENT]:
        if name not in values:
            continue
        v = np.asarray(values[name])
        v = v.reshape((chains, -1) + v.shape[1:])
        if v.ndim == 2:
            out[name] = v
        else:
            for k in np.ndindex(v.shape[2:]):
                out[f"{name}{list(k)}"] = v[(slice(None), slice(None)) + k]
    return out


def convergence(judged: dict) -> tuple[float, float, float]:
    """``(max R-hat, min bulk ESS, min tail ESS)`` over the judged draws."""
    import arviz as az

    r_hat, bulk, tail = [], [], []
    for v in judged.values():
        if np.ptp(v) == 0:  # a constant (a parameter pinned by the model): no information
            continue
        r_hat.append(float(az.rhat(v)))
        bulk.append(float(az.ess(v, method="bulk")))
        tail.append(float(az.ess(v, method="tail")))
    if not bulk:
        return 1.0, math.inf, math.inf
    return max(r_hat), min(bulk), min(tail)


def until_converged(pot: Potential, problem: Problem, settings: InferenceSettings):
    """The ``more`` rule of :func:`~granular_hammer.inference.sampling.run_nuts` for
    ``draws="auto"``: done when every variable that the verdict judges has R-hat <=
    :data:`~granular_hammer.inference.posterior.R_HAT_TARGET` and bulk and tail ESS >=
    the target; otherwise as many more draws as the ESS so far says are missing
    (+20 %), at least a quarter of those drawn and at most as many again. Prints each
    round's numbers."""
    def more(draws) -> int:
        n = draws.x.shape[1]
        values = constrained(pot, problem, draws.x.reshape(-1, draws.x.shape[-1]))
        r_hat, bulk, tail = convergence(judged_draws(values, settings.chains))
        done = r_hat <= R_HAT_TARGET and min(bulk, tail) >= settings.ess_target
        ratio = settings.ess_target / max(min(bulk, tail), 1.0)
        # at least a quarter of the draws so far, at most as many again: a round whose
        # ESS is still poor (an early check, a chain that has not mixed yet) does not
        # commit the run to the cap at once
        extra = 0 if done else min(max(math.ceil(n * (1.2 * ratio - 1.0)), math.ceil(n / 4)),
                                   n)
        if settings.progress_bar:
            log.info(f"  draws auto: {n}/chain, max R-hat {r_hat:.3f}, min ESS bulk {bulk:.0f} "
                     f"tail {tail:.0f}" + ("" if done else f": {extra} more per chain"))
        return extra

    return more


__all__ = ["IMPORTANCE_DRAWS", "JUDGED_PER_EXPERIMENT", "Fit", "convergence",
           "first_auto_draws", "importance_fit", "judged_draws", "run_mcmc", "sampled_problem",
           "until_converged", "uses_importance"]
