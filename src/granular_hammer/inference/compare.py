"""Model comparison: unbounded versus confined friction, by PSIS-LOO and by
leave-future-out prediction (``granular-hammer compare``).

* **PSIS-LOO** (ArviZ) on the pointwise log-likelihood of each fit. With process
  noise the pointwise terms are the Kalman filter's one-step-ahead densities
  ``log p(y_k | y_<k, theta)``, whose sum is the exact log-likelihood.
* **Leave-future-out**: because blows are sequential, the honest test of a model is
  to predict the rest of each series from its beginning. Each model is refitted on
  the first ``fraction`` of every series; the score of experiment ``e`` is
  ``log mean_s p(y_future | y_past, theta_s)`` over the refit's draws, with the joint
  predictive density of the future blows from the same filter (it conditions each
  future blow on the measured ones before it). With ``increment_scatter = 0`` the
  filter reduces to independent photo errors, so the measurement-only model is
  scored the same way.

Both come per experiment and in total; a positive ``elpd_diff`` favours the model
in its column name.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from scipy.special import logsumexp

from granular_hammer.data.schema import Dataset
from granular_hammer.inference import sites
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.inference.kalman import SeriesParameters, innovation_log_densities
from granular_hammer.inference.model import FRICTION_POPULATIONS
from granular_hammer.inference.problem import MODELS, Problem, prepare
from granular_hammer.physics.laws import JANSSEN, law_named, law_names, owned_values
from granular_hammer.precision import enable_float64


def truncate(dataset: Dataset, fraction: float) -> tuple[Dataset, dict[str, int]]:
    """Each series cut to its first ``fraction`` of blows (at least 3 blows kept)."""
    cut, keep = {}, []
    for exp_id, rows in dataset.impacts.groupby("experiment_id", sort=False):
        last = int(rows["impact"].max())
        cut[exp_id] = max(3, int(math.floor(fraction * last)))
        keep.append(rows[rows["impact"] <= cut[exp_id]])
    impacts = pd.concat(keep).sort_index()
    return Dataset(dataset.experiments, impacts, dataset.source + f" (first {fraction:.0%})"), cut


def series_parameter_draws(posterior, problem: Problem, thin: int = 1) -> SeriesParameters:
    """:class:`SeriesParameters` of every ``thin``-th draw, fields ``(draws, experiments)``
    (a measurement-noise fit has no increment scatter: 0; the tip pressure and the
    exponent and the history term where the fit has them, on the experiments whose law
    uses them)."""
    n_exp = len(problem.law)

    def flat(name, per_experiment):
        value = np.asarray(posterior[name])
        value = value.reshape((-1,) + value.shape[2:])[::thin]
        return value if per_experiment else np.repeat(value[:, None], n_exp, axis=1)

    noise = flat(sites.NOISE, False)
    scatter = flat(sites.SCATTER, False) if sites.SCATTER in posterior else np.zeros_like(noise)
    values = {name: np.asarray(value) for name, value in owned_values(
        problem.law, {name: flat(name, False) for name in problem.law_parameters
                      if name in posterior}).items()}
    return SeriesParameters(flat(sites.K_V_EXPERIMENT, True), flat(sites.K_Z_EXPERIMENT, True),
                            flat(sites.LAMBDA_EXPERIMENT, True), noise, scatter, values or None)


@functools.partial(jax.jit, static_argnames="include_weight")
def _future_scores(problem, future, params, include_weight=False):
    """Per experiment, the filter's log density of the blows marked ``future`` given
    the ones before them (one draw). The data are an argument: one compilation per
    data shape."""
    one = functools.partial(innovation_log_densities, method=problem.solver,
                            include_weight=include_weight)
    per_impact = jax.vmap(one)(params, problem.experiments, problem.depth, problem.mask,
                               problem.law_choice)
    return jnp.sum(jnp.where(future & problem.mask, per_impact, 0.0), axis=1)


def future_log_density(posterior, dataset: Dataset, model: str, cut: dict[str, int],
                       thin: int = 1, include_weight: bool = False,
                       law: str = "lateral") -> pd.Series:
    """Per experiment: ``log mean_s p(y_{k > cut} | y_{k <= cut}, theta_s)`` [nats]."""
    problem = prepare(dataset, model, law)
    draws = series_parameter_draws(posterior, problem, thin)
    impact = jnp.arange(1, problem.n_impacts + 1)
    future = jnp.asarray([impact > cut[i] for i in problem.experiment_ids])
    scores = np.stack([np.asarray(_future_scores(
        problem, future, jax.tree.map(lambda f, s=s: jnp.asarray(f[s]), draws),
        include_weight=include_weight)) for s in range(draws.noise.shape[0])])  # (draws, exp)
    values = logsumexp(scores, axis=0) - math.log(scores.shape[0])
    return pd.Series(values, index=problem.experiment_ids, name=model)


def pointwise_loo(idata) -> tuple[pd.Series, object]:
    """Per-experiment PSIS-LOO elpd and the ArviZ ``ELPDData`` of the whole fit."""
    import arviz as az

    loo = az.loo(idata, pointwise=True, var_name="depth")
    experiment = idata.log_likelihood["experiment_id"].values
    per = pd.Series(np.asarray(loo.loo_i), index=experiment).groupby(level=0, sort=False).sum()
    return per, loo


def candidate_settings(name: str, settings: InferenceSettings) -> InferenceSettings:
    """The settings of one candidate of a comparison: a way of placing the Janssen-like
    law (``unbounded``, ``confined``, ``auto``: :data:`~granular_hammer.inference.problem.MODELS`)
    with ``settings.law`` elsewhere, or a friction law (``lateral``, ``lateral+tip``,
    ``power``: :data:`~granular_hammer.physics.laws.LAWS`) for the experiments that
    ``settings.model`` leaves without walls (``janssen``: ``--model confined``), either
    optionally ending in ``@shared`` or ``@per-law``: its K_z population
    (``InferenceSettings.friction_population``), e.g. ``lateral+hardening@per-law``."""
    name, _, population = name.partition("@")
    if population:
        if population not in FRICTION_POPULATIONS:
            raise ValueError(f"unknown K_z population {population!r} in a candidate; use "
                             f"@{' or @'.join(FRICTION_POPULATIONS)}")
        settings = replace(settings, friction_population=population)
    if name in MODELS:
        return replace(settings, model=name)
    if name == JANSSEN.name:
        return replace(settings, model="confined")
    if name in law_names():
        return replace(settings, law=name)
    raise ValueError(f"unknown model or law {name!r}; use one of "
                     + ", ".join(MODELS + law_names()))


def compare_models(dataset: Dataset, settings: InferenceSettings,
                   models=("unbounded", "confined"), fraction: float = 0.5,
                   leave_future_out: bool = True):
    """Fit each candidate (and its truncated refit) and tabulate LOO and LFO.

    ``models``: names of candidates, models or laws (see :func:`candidate_settings`).
    Returns ``(per_experiment, totals, fits)``: per-experiment elpd columns
    ``loo_<name>``, ``lfo_<name>`` and, for two candidates, their differences; totals
    per candidate (elpd, se, p_loo, Pareto k > 0.7 count, LFO elpd and rank); the
    fitted InferenceData per candidate.
    """
    enable_float64()  # the package computes in float64 (granular_hammer.precision)
    import warnings

    ratio = pd.Series(dataset.confinement(), index=dataset.experiment_ids)
    per = pd.DataFrame({"d_over_D": ratio})
    totals, fits = [], {}
    if leave_future_out:
        past, cut = truncate(dataset, fraction)
    for model in models:
        candidate = candidate_settings(model, settings)
        idata, table, diagnostics, _ = infer(dataset, candidate)
        fits[model] = idata
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ArviZ warns on high Pareto k: counted below
            loo_e, loo = pointwise_loo(idata)
        per[f"loo_{model}"] = loo_e
        row = {"model": model, "elpd_loo": float(loo.elpd_loo), "se": float(loo.se),
               "p_loo": float(loo.p_loo),
               "pareto_k_over_0.7": int(np.sum(np.asarray(loo.pareto_k) > 0.7)),
               # how the fit drew (importance or nuts) and that path's own figures
               "path": diagnostics.path, "ok": diagnostics.ok,
               "pareto_k_importance": diagnostics.pareto_k,
               "max_r_hat": diagnostics.max_r_hat, "divergences": diagnostics.divergences,
               "at_prior_bound": "; ".join(diagnostics.at_bound),
               "target_accept": diagnostics.target_accept}
        # the law's own parameter (n of the power law, K_p of the tip pressure, beta of
        # the history term, ...): the first the law owns
        owned = law_named(candidate.law).parameter_names if candidate.law in law_names() else ()
        extra = next((name for name in owned if name in table.index), None)
        row["law_parameter"] = extra or ""
        for column, key in (("mean", "law_parameter_mean"), ("sd", "law_parameter_sd"),
                            ("hdi_3%", "law_parameter_hdi_3%"),
                            ("hdi_97%", "law_parameter_hdi_97%")):
            row[key] = float(table.loc[extra, column]) if extra else float("nan")
        if leave_future_out:
            past_idata, _, past_diag, _ = infer(past, candidate)
            lfo_e = future_log_density(past_idata.posterior, dataset, candidate.model, cut,
                                       include_weight=settings.include_weight,
                                       law=candidate.law)
            per[f"lfo_{model}"] = lfo_e
            row["elpd_lfo"] = float(lfo_e.sum())
            row["lfo_path"] = past_diag.path
            row["lfo_ok"] = past_diag.ok
            row["lfo_pareto_k_importance"] = past_diag.pareto_k
            row["lfo_divergences"] = past_diag.divergences
            row["lfo_max_r_hat"] = past_diag.max_r_hat
            row["lfo_at_prior_bound"] = "; ".join(past_diag.at_bound)
            row["lfo_target_accept"] = past_diag.target_accept
        totals.append(row)
    if len(models) == 2:
        a, b = models
        per[f"loo_diff_{b}_minus_{a}"] = per[f"loo_{b}"] - per[f"loo_{a}"]
        if leave_future_out:
            per[f"lfo_diff_{b}_minus_{a}"] = per[f"lfo_{b}"] - per[f"lfo_{a}"]
    per.index.name = "experiment_id"
    totals = pd.DataFrame(totals)
    if len(fits) > 1:
        import arviz as az

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ranked = az.compare(fits, ic="loo", var_name="depth")
        totals["loo_rank"] = [int(ranked.loc[m, "rank"]) for m in totals["model"]]
        totals["elpd_diff"] = [float(ranked.loc[m, "elpd_diff"]) for m in totals["model"]]
        totals["dse"] = [float(ranked.loc[m, "dse"]) for m in totals["model"]]
        if leave_future_out:
            totals["lfo_rank"] = totals["elpd_lfo"].rank(ascending=False).astype(int)
            totals["lfo_diff"] = totals["elpd_lfo"].max() - totals["elpd_lfo"]
    return per, totals, fits


__all__ = ["candidate_settings", "compare_models", "future_log_density", "pointwise_loo",
           "series_parameter_draws", "truncate"]
