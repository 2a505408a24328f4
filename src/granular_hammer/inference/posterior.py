"""A finished run as ArviZ data: conversion, posterior predictive, summary, verdict.

Observations lie along one ``observation`` dimension with ``experiment_id`` and
``impact`` coordinates; per-experiment variables have an ``experiment`` dimension.
With process noise the pointwise log-likelihood is the Kalman filter's one-step-ahead
density of each measured depth (their sum is the exact log-likelihood), and the
posterior predictive series are simulated with increment scatter and photo error.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.caches import cached
from granular_hammer.devices import AXIS, batch_mesh
from granular_hammer.inference import sites
from granular_hammer.inference.importance import PARETO_K_MAX
from granular_hammer.inference.mcmc import Fit
from granular_hammer.inference.problem import Problem
from granular_hammer.inference.settings import ESS_TARGET, R_HAT_TARGET
from granular_hammer.units import to_mm

PREDICTIVE_DRAWS = 1000
"""The posterior predictive keeps every k-th draw of each chain, about this many in all
(the log-likelihood keeps every draw in memory, for compare's LOO; ``posterior.nc``
keeps those the predictive kept: ``data.results.stored_draws``): a 94 % band needs no more, and the
full 4 x 1000 draws of 1200 depths made ``posterior.nc`` 73 MB, half of it predictive,
and cost about 1.5 s of every ``infer`` in writing and quantiles."""


def predictive_thinning(chains: int, draws: int, target: int = PREDICTIVE_DRAWS) -> int:
    """The step k of the predictive's draws: the smallest keeping at most ``target``."""
    return max(1, math.ceil(chains * draws / target))


def to_inference_data(fit: Fit, problem: Problem, seed: int = 0,
                      pointwise_draws: str = "all"):
    """ArviZ InferenceData with posterior, sample_stats, posterior_predictive (every
    k-th draw: :data:`PREDICTIVE_DRAWS`, the ``draw`` coordinate says which),
    log_likelihood and observed_data; observations along one ``observation``
    dimension with ``experiment`` and ``impact`` coordinates. ``pointwise_draws``:
    ``"all"``, the log-likelihood at every draw (``compare``'s PSIS-LOO), or
    ``"predictive"``, at the predictive's draws only (what ``posterior.nc`` keeps:
    with process noise each draw costs a filter pass and a simulated campaign, and
    the thinned draws alone are a quarter of them at 4 x 1000). ``fit`` is not
    modified (a second conversion gives the same result)."""
    import arviz as az

    if pointwise_draws not in ("all", "predictive"):
        raise ValueError(f"pointwise_draws is 'all' or 'predictive', not {pointwise_draws!r}")
    samples = dict(fit.samples)
    stats = fit.stats
    mask = np.asarray(problem.mask)
    rows, cols = np.nonzero(mask)
    observed = np.asarray(problem.depth)[rows, cols]
    rng = np.random.default_rng(seed)
    step = predictive_thinning(*np.shape(samples[sites.NOISE])[:2])
    # the draws whose pointwise quantities are computed: all, or the predictive's only
    pointwise = (samples if pointwise_draws == "all" else
                 {k: np.asarray(v)[:, ::step] for k, v in samples.items()})
    sigma = np.asarray(pointwise[sites.NOISE])[..., None]
    if fit.noise == "measurement":
        mean = np.asarray(pointwise[sites.DEPTH_MODEL])[..., rows, cols]
        predictive = mean + sigma * rng.standard_normal(mean.shape)
        log_lik = (-0.5 * ((observed - mean) / sigma) ** 2 - np.log(sigma)
                   - 0.5 * math.log(2 * math.pi))
        samples.pop(sites.DEPTH_MODEL)
    elif fit.noise == "process":
        predictive, log_lik = _process_noise_draws(pointwise, problem, rng, fit.include_weight)
        predictive, log_lik = predictive[..., rows, cols], log_lik[..., rows, cols]
    else:
        raise ValueError(f"unknown noise model {fit.noise!r}")
    if pointwise_draws == "all":
        predictive = predictive[:, ::step]
    posterior, dims = {}, {}
    for name, value in samples.items():
        value = np.asarray(value)
        posterior[name] = value
        if name in sites.EXPERIMENT_SITES:
            dims[name] = ["experiment"]
        elif name == sites.ETA_K:
            dims[name] = ["prefactor"]
        elif value.ndim == 3:
            dims[name] = ["container"]
    obs_coords = {"observation": np.arange(len(rows))}
    coords = {"experiment": list(problem.experiment_ids), **obs_coords}
    if sites.ETA_K in samples:
        coords["prefactor"] = [sites.K_V, sites.K_Z]
    if problem.any_confined:
        coords["container"] = [f"D={to_mm(d):.1f}mm" for d in problem.containers]
    idata = az.from_dict(
        posterior=posterior,
        sample_stats={
            "diverging": np.asarray(stats["diverging"]),
            "n_steps": np.asarray(stats["num_steps"]),
            "acceptance_rate": np.asarray(stats["accept_prob"]),
            "lp": -np.asarray(stats["potential_energy"]),
        },
        posterior_predictive={"depth": predictive},
        log_likelihood={"depth": log_lik},
        observed_data={"depth": observed},
        coords=coords,
        dims={**dims, "depth": ["observation"]},
    )
    # the sampler's settings that these draws came from (ArviZ keeps them with the stats)
    idata.sample_stats.attrs.update({"target_accept": fit.target_accept,
                                     "divergences_before_retry": fit.divergences_before_retry,
                                     "path": fit.path})
    if fit.importance is not None:  # netCDF attributes are numbers and strings
        idata.sample_stats.attrs.update({
            "pareto_k": fit.importance["pareto_k"], "importance_rounds": fit.importance["rounds"],
            "importance_proposals": fit.importance["proposals"],
            "importance_min_ess": min(fit.importance["ess"].values(), default=math.inf),
            "importance_weights_ess": fit.importance["weights_ess"]})
    experiment_of_obs = np.asarray(problem.experiment_ids)[rows]
    kept = np.arange(0, samples[sites.NOISE].shape[1], step)
    for group in ("posterior_predictive", "log_likelihood", "observed_data"):
        ds = idata[group].assign_coords(experiment_id=("observation", experiment_of_obs),
                                        impact=("observation", cols + 1))
        if group == "posterior_predictive" or (group == "log_likelihood"
                                               and pointwise_draws == "predictive"):
            ds = ds.assign_coords(draw=kept)  # the posterior's draws that it kept
        setattr(idata, group, ds)
    idata.posterior.attrs.update({
        "model": problem.model, "noise": fit.noise, "chain_method": fit.chain_method,
        "include_weight": int(fit.include_weight), "open_law": problem.open_law,
        "friction_population": ("per-law" if sites.K_Z_JANSSEN in fit.samples else "shared"),
        "confined_experiments": ",".join(np.asarray(problem.experiment_ids)[problem.confined]),
        "units": "K_v, K_z, A, B, N_c dimensionless; lambda_m, z_c_m, sigma_m in metres",
        "float64": 1,
    })
    return idata


def _one_predictive_draw(problem: Problem, draw: dict, factors, errors,
                         include_weight: bool = False):
    """One posterior draw (``draw``: the variables of :func:`_draw_names`): a simulated
    series per experiment with increment scatter and photo error, and the filter's
    one-step-ahead log density of each measured depth."""
    from granular_hammer.inference.kalman import SeriesParameters, innovation_log_densities
    from granular_hammer.physics.laws import owned_values
    from granular_hammer.physics.ode import campaign_series

    n_exp = problem.depth.shape[0]
    law = jnp.asarray(problem.law)
    sigma, scatter = draw[sites.NOISE], draw[sites.SCATTER]
    values = owned_values(law, {name: draw[name] for name in problem.law_parameters})
    params = SeriesParameters(draw[sites.K_V_EXPERIMENT], draw[sites.K_Z_EXPERIMENT],
                              draw[sites.LAMBDA_EXPERIMENT], jnp.full(n_exp, sigma),
                              jnp.full(n_exp, scatter), values or None)
    method = problem.solver
    series = campaign_series(problem.experiments, params.prefactors, problem.n_impacts,
                             problem.law_choice, method=method,
                             increment_factors=jnp.exp(scatter * factors),
                             include_weight=include_weight)
    log_lik = jax.vmap(functools.partial(innovation_log_densities, method=method,
                                         include_weight=include_weight))(
        params, problem.experiments, problem.depth, problem.mask, problem.law_choice)
    return series.depth + sigma * errors, log_lik


def _draw_names(problem: Problem) -> tuple[str, ...]:
    """The posterior variables one predictive draw needs."""
    names = (sites.K_V_EXPERIMENT, sites.K_Z_EXPERIMENT, sites.LAMBDA_EXPERIMENT, sites.NOISE,
             sites.SCATTER)
    return names + tuple(problem.law_parameters)


@cached(maxsize=8)
def _predictive_chunk(mesh, include_weight: bool):
    """Draws in chunks, the data an argument: compiled once per data shape. Each
    chunk is split along the draws over ``mesh`` (the local devices: one per chain
    with parallel chains on CPU) with ``shard_map``, so that every device runs its
    part on its own, Newton loops included, without cross-device traffic."""
    from jax.sharding import PartitionSpec

    draws = PartitionSpec(AXIS)
    one = functools.partial(_one_predictive_draw, include_weight=include_weight)
    vmapped = jax.vmap(one, in_axes=(None, 0, 0, 0))
    from granular_hammer.compile_cache import identity, stored_jit

    sharded = jax.shard_map(vmapped, mesh=mesh, in_specs=(PartitionSpec(), draws, draws, draws),
                            out_specs=(draws, draws), check_vma=False)
    origin = f"{identity(_one_predictive_draw)}|{include_weight}"
    return stored_jit(sharded, "predictive", origin, mesh=mesh)


def _process_noise_draws(samples, problem: Problem, rng, include_weight: bool = False,
                         chunk: int = 64):
    """Posterior predictive series (simulated with increment scatter and photo error)
    and per-observation one-step-ahead log densities, for every draw."""
    names = _draw_names(problem)
    shape = np.shape(samples[sites.NOISE])
    flat = {k: np.reshape(np.asarray(samples[k]), (-1,) + np.shape(samples[k])[2:])
            for k in names}
    n_draws, n_exp, n = flat[sites.NOISE].shape[0], problem.depth.shape[0], problem.n_impacts
    predictive = np.empty((n_draws, n_exp, n))
    log_lik = np.empty((n_draws, n_exp, n))
    mesh = batch_mesh()
    n_dev = mesh.devices.size
    chunk = n_dev * -(-min(chunk, n_draws) // n_dev)
    pending = []
    for start in range(0, n_draws, chunk):
        # Every call has the same shape (the last chunk is padded): one compilation.
        index = np.minimum(np.arange(start, start + chunk), n_draws - 1)
        draw = {name: jnp.asarray(flat[name][index]) for name in names}
        factors, errors = (jnp.asarray(rng.standard_normal((chunk, n_exp, n)))
                           for _ in range(2))
        # Dispatch is asynchronous: results are read once everything is queued.
        pending.append((start, _predictive_chunk(mesh, include_weight)(problem, draw, factors,
                                                                       errors)))
    for start, (pred, ll) in pending:
        m = min(start + chunk, n_draws) - start
        predictive[start:start + m] = np.asarray(pred)[:m]
        log_lik[start:start + m] = np.asarray(ll)[:m]
    return (predictive.reshape(shape + (n_exp, n)), log_lik.reshape(shape + (n_exp, n)))




PREDICTIVE_BAND = (0.03, 0.97)
"""Quantiles of the posterior-predictive band (94 %, ArviZ's default HDI mass)."""


def predictive_residuals(idata, band=PREDICTIVE_BAND):
    """Per measured depth: the data against the posterior predictive (a DataFrame with
    ``experiment_id``, ``impact``, ``depth_m``, ``median_m``, ``lo_m``, ``hi_m``,
    ``residual_m`` = data - median, and ``inside`` the band)."""
    import pandas as pd

    pp = idata.posterior_predictive[sites.DEPTH].stack(sample=("chain", "draw")).values
    obs = idata.observed_data
    lo, mid, hi = np.quantile(pp, [band[0], 0.5, band[1]], axis=1)
    depth = np.asarray(obs[sites.DEPTH].values, float)
    return pd.DataFrame({"experiment_id": obs["experiment_id"].values,
                         "impact": np.asarray(obs["impact"].values, int), "depth_m": depth,
                         "median_m": mid, "lo_m": lo, "hi_m": hi, "residual_m": depth - mid,
                         "inside": (depth >= lo) & (depth <= hi)})


def residual_summary(residuals):
    """Residual structure per experiment, from :func:`predictive_residuals`: the mean
    residual over the first and the second half of the series' blows (a model that
    is right has both near 0; a series that sinks faster first and slower later than
    the model can shows a positive first half), the largest |residual|, and the
    fraction of depths inside the band."""
    import pandas as pd

    rows = []
    for exp_id, group in residuals.groupby("experiment_id", sort=False):
        half = 0.5 * group["impact"].max()
        early, late = group[group["impact"] <= half], group[group["impact"] > half]
        rows.append({"experiment_id": exp_id, "blows": len(group),
                     "first_half_mean_m": early["residual_m"].mean(),
                     "second_half_mean_m": late["residual_m"].mean() if len(late) else np.nan,
                     "largest_abs_m": group["residual_m"].abs().max(),
                     "inside_fraction": group["inside"].mean()})
    return pd.DataFrame(rows)


def summarize(idata):
    """``az.summary`` (mean, sd, hdi_3%, hdi_97%, r_hat, ess_bulk, ess_tail, ...) with
    the key rows first, then per-experiment K_v, K_z, z_c and N_c."""
    import arviz as az

    names = [n for n in sites.summary_head() if n in idata.posterior]
    names += [sites.K_V_EXPERIMENT, sites.K_Z_EXPERIMENT, sites.CROSSOVER_DEPTH,
              sites.CROSSOVER_IMPACTS]
    names = [n for n in names if n in idata.posterior]
    table = az.summary(idata, var_names=names, hdi_prob=0.94, round_to="none")
    return table.rename(index=sites.DISPLAY_NAMES)


@dataclass
class Diagnostics:
    max_r_hat: float
    min_ess_bulk: float
    min_ess_tail: float
    divergences: int
    n_samples: int
    non_finite: int = 0  # draws in which a judged parameter is NaN or infinite
    # parameters piled against a hard bound of their prior (:func:`at_prior_bounds`)
    at_bound: tuple[str, ...] = ()
    # the sampler's target acceptance of the run whose draws these are (NaN where the
    # InferenceData does not record it), and the divergences of a first run that was
    # sampled again at a higher target (0: one run)
    target_accept: float = float("nan")
    divergences_before_retry: int = 0
    # how the draws were made: "nuts", or "importance" (then max_r_hat is NaN, the ESS
    # are the importance sampling's and pareto_k its PSIS k-hat)
    path: str = "nuts"
    pareto_k: float = float("nan")

    @property
    def ok(self) -> bool:
        if self.path == "importance":
            return (self.pareto_k < PARETO_K_MAX and self.min_ess_bulk >= ESS_TARGET
                    and self.non_finite == 0 and not self.at_bound)
        return (self.max_r_hat <= R_HAT_TARGET and self.min_ess_bulk >= ESS_TARGET
                and self.min_ess_tail >= ESS_TARGET and self.divergences == 0
                and self.non_finite == 0 and not self.at_bound)

    @property
    def failed(self) -> bool:
        """Draws that are not numbers: the sampler never found a valid point."""
        return self.non_finite > 0

    def verdict(self) -> str:
        if self.path == "importance":
            lines = [f"diagnostics (importance sampling at the Laplace approximation): Pareto "
                     f"k-hat {self.pareto_k:.2f} (want < {PARETO_K_MAX}), min ESS "
                     f"{self.min_ess_bulk:.0f} (want >= {ESS_TARGET}), {self.n_samples} "
                     "resampled draws"]
            if self.ok:
                lines.append("verdict: OK - the importance weights are reliable and the "
                             "posterior is well covered")
                return "\n".join(lines)
        else:
            lines = [
                f"diagnostics: max R-hat {self.max_r_hat:.3f} (want <= {R_HAT_TARGET}), min "
                f"bulk ESS {self.min_ess_bulk:.0f}, min tail ESS {self.min_ess_tail:.0f} (want "
                f">= {ESS_TARGET}), divergences {self.divergences} of {self.n_samples}"]
            if self.ok:
                lines.append("verdict: OK - chains agree and the posterior is well explored")
                return "\n".join(lines)
        if self.failed:
            lines.append(f"verdict: FAILED - {self.non_finite} of {self.n_samples} draws are "
                         "not numbers (NaN or infinite): the sampler never left an invalid "
                         "point, so there is no posterior here; check the data and the notes "
                         "above, or try --no-hierarchical or another --law")
            return "\n".join(lines)
        lines.append("verdict: CHECK -")
        if self.path == "importance":
            lines.append("  the importance weights do not pass (k-hat or ESS): run with "
                         "--sampler nuts")
        elif math.isnan(self.max_r_hat):
            lines.append("  R-hat undefined: it compares chains, and this run has one; run "
                         "--chains 2 or more")
        elif self.max_r_hat > R_HAT_TARGET:
            lines.append(f"  R-hat > {R_HAT_TARGET}: chains disagree; run longer (--warmup, "
                         "--draws) or check for multimodality in the pair plot")
        if min(self.min_ess_bulk, self.min_ess_tail) < ESS_TARGET:
            lines.append(f"  ESS < {ESS_TARGET}: too few effective draws for stable intervals; "
                         "raise --draws or --chains")
        if self.divergences:
            lines.append("  divergences: the sampler met curvature it could not follow; raise "
                         "--target-accept and --retry-target-accept (e.g. 0.95 and 0.99) "
                         "or try --no-hierarchical")
        for said in self.at_bound:
            lines.append(f"  {said}: the prior's bound, not the data, sets it (and a "
                         "sampler pressed against a bound mixes badly); widen the bound "
                         "(inference.model.Priors) or take another law")
        return "\n".join(lines)


# A parameter is against a bound when more than this share of its draws lie within
# BOUND_BAND of the prior's range from it (a posterior that the prior alone shapes,
# normal(2, 0.5) on [1, 8] for n, puts 3 % within 1 % of the range of its lower bound)
BOUND_SHARE = 0.10
BOUND_BAND = 0.01


def at_prior_bounds(posterior, bounds: dict) -> tuple[str, ...]:
    """One sentence per parameter whose draws pile against a hard bound of its
    prior: ``bounds`` maps a site to ``(low, high)``, as
    :meth:`~granular_hammer.inference.model.Priors.hard_bounds` gives them."""
    said = []
    for name, (low, high) in bounds.items():
        if name not in posterior:
            continue
        draws = np.asarray(posterior[name], dtype=float).ravel()
        band = BOUND_BAND * (high - low)
        for side, edge, near in (("lower", low, draws <= low + band),
                                 ("upper", high, draws >= high - band)):
            share = float(np.mean(near))
            if share > BOUND_SHARE:
                said.append(f"{sites.DISPLAY_NAMES.get(name, name)} = {draws.mean():.3g} +- "
                            f"{draws.std():.2g} piles against its prior's {side} bound "
                            f"{edge:g} ({share:.0%} of the draws within {band:.2g} of it)")
    return tuple(said)


def diagnose(idata, table, bounds: dict | None = None) -> Diagnostics:
    """Convergence (R-hat, ESS, divergences), draws that are not numbers, and, with
    ``bounds`` (site -> (low, high) of a truncated prior), parameters piled against a
    bound."""
    key = table.loc[[n for n in table.index if not n.startswith(("z_c_m", "N_c"))]]
    divergences = int(np.asarray(idata.sample_stats["diverging"]).sum())
    n = int(np.prod(np.asarray(idata.sample_stats["diverging"]).shape))
    bad = np.zeros(np.asarray(idata.sample_stats["diverging"]).shape, dtype=bool)
    for name in (sites.K_V, sites.K_Z, sites.K_V_EXPERIMENT, sites.K_Z_EXPERIMENT):
        if name in idata.posterior:
            values = np.asarray(idata.posterior[name])
            bad |= ~np.isfinite(values.reshape(values.shape[:2] + (-1,))).all(axis=2)
    attrs = idata.sample_stats.attrs
    path = str(attrs.get("path", "nuts"))
    if path == "importance":  # the resample has no chains: its own figures
        r_hat = float("nan")
        bulk = tail = float(attrs.get("importance_min_ess", float("nan")))
    else:
        r_hat, bulk, tail = (float(key["r_hat"].max()), float(key["ess_bulk"].min()),
                             float(key["ess_tail"].min()))
    return Diagnostics(r_hat, bulk, tail, divergences, n, int(bad.sum()),
                       at_prior_bounds(idata.posterior, bounds or {}),
                       float(attrs.get("target_accept", float("nan"))),
                       int(attrs.get("divergences_before_retry", 0)), path,
                       float(attrs.get("pareto_k", float("nan"))))


def with_importance_ess(table, fit: Fit, problem: Problem):
    """The summary of an importance-sampled fit: R-hat NaN (a resample has no chains)
    and the ESS columns the importance sampling's for the rows the verdict judges
    (NaN for the others), so that no figure of the resample passes for a diagnostic."""
    if fit.path != "importance":
        return table
    ids = list(problem.experiment_ids)
    ess = {}
    for name, value in fit.importance["ess"].items():
        base, _, index = name.partition("[")
        if index:
            base = f"{base}[{ids[int(index.rstrip(']').split(',')[0])]}]"
        ess[sites.DISPLAY_NAMES.get(base, base)] = value
    table = table.copy()
    table["r_hat"] = float("nan")
    for column in ("ess_bulk", "ess_tail"):
        table[column] = [ess.get(row, float("nan")) for row in table.index]
    return table


__all__ = ["BOUND_BAND", "BOUND_SHARE", "PREDICTIVE_BAND", "Diagnostics", "at_prior_bounds",
           "with_importance_ess",
           "diagnose", "predictive_residuals", "residual_summary", "summarize",
           "to_inference_data"]
