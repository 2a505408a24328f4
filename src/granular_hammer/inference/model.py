"""Priors and the numpyro model of a campaign.

Partially pooled (hierarchical) by default: population prefactors ``K_v``, ``K_z`` with log-normal
priors; each experiment (a separate bed preparation) has its own
``log K ~ Normal(log K_pop, tau)`` with an inferred spread ``tau``, in one of two
parameterisations of the same model: classic (K_z centred, K_v non-centred), or,
where the problem carries centring constants, centred on what each series itself
says (:func:`_data_centred`: no funnel when the spreads vanish, as on clean data);
where the Janssen-like law applies, ``lambda = (lambda/D) * D`` with one
inferred ratio (a Janssen length proportional to the container diameter), or one
free ``lambda`` per container. The depths are either the model's plus independent
Gaussian photo error of inferred sd ``sigma`` (``noise="measurement"``), or a
state-space model with impact-to-impact scatter marginalised by the Kalman filter
(``noise="process"``, the default of ``infer``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import numpyro
import numpyro.distributions as dist

from granular_hammer.caches import cached
from granular_hammer.choices import FRICTION_POPULATIONS, NOISE_MODELS
from granular_hammer.inference import sites
from granular_hammer.inference.likelihood import (
    SeriesParameters,
    campaign_depths,
    campaign_log_likelihood,
)
from granular_hammer.inference.problem import Problem
from granular_hammer.paper import scaling_amplitudes
from granular_hammer.physics.laws import PARAMETERS, owned_values
from granular_hammer.physics.ode import SolverOptions

# How the experiments' prefactors are tied: "partial" (the hierarchy: each bed
# preparation's log K drawn around the population's with an inferred spread),
# "complete" (one K_v and one K_z for all) or "none" (each experiment's own under the
# population priors: what the hierarchy's centring constants are estimated from).
POOLINGS = ("partial", "complete", "none")


def splits_friction(problem: Problem, friction_population: str) -> bool:
    """Whether ``friction_population`` gives the Janssen-law experiments a population
    K_z of their own on ``problem``: ``"per-law"`` where there are experiments under
    both the Janssen-like law and an open-bed law (static)."""
    return friction_population == "per-law" and problem.any_confined and problem.any_open


@dataclass(frozen=True)
class Priors:
    """Weakly informative priors, in log space, and why.

    Granular drag prefactors are O(1-100) for slender bodies (the paper finds
    K_v ~ 6, K_z ~ 15 by eye); the priors below are wide enough that the data,
    not the prior, decide (a factor e = 2.7 per sd, centred away from the paper's
    numbers on purpose).
    """

    log_inertial: tuple[float, float] = (math.log(4.0), 1.0)  # K_v: median 4, 95% in [0.6, 28]
    log_friction: tuple[float, float] = (math.log(10.0), 1.0)  # K_z: median 10, 95% [1.4, 71]
    spread: float = 0.3  # half-normal scale of the between-preparation log-sd
    log_noise: tuple[float, float] = (math.log(0.5e-3), 1.0)  # sigma [m]: median 0.5 mm
    log_janssen_ratio: tuple[float, float] = (math.log(0.4), 0.75)  # lambda/D: median 0.4
    increment_scatter: float = 0.2  # half-normal scale of the log-sd of each blow's increment
    # The law parameters' priors are the table's (granular_hammer.law_table: K_p, n,
    # beta and why); ``law_parameters`` replaces some, as ``(("n", ("truncated-normal",
    # 2.0, 0.3, 1.0, 8.0)),)``.
    law_parameters: tuple[tuple[str, tuple], ...] = ()

    def law_prior(self, name: str) -> tuple:
        """The prior of the law parameter ``name``: this one's, else the table's."""
        return dict(self.law_parameters).get(name, PARAMETERS[name].prior)

    def hard_bounds(self) -> dict:
        """The sites whose prior has hard bounds, with ``(low, high)``: what
        :func:`~granular_hammer.inference.posterior.diagnose` checks the draws against."""
        bounds = {}
        for name in PARAMETERS:
            prior = self.law_prior(name)
            if prior[0] == "truncated-normal":
                bounds[name] = tuple(prior[3:5])
        return bounds


def _law_parameter(name: str, prior: tuple):
    """Sample the law parameter ``name`` under ``prior`` (a population-level site)."""
    kind, *numbers = prior
    if kind == "half-normal":
        # signed, like the spreads: |t| is smooth through 0 (the paper's law)
        return jnp.abs(_signed_scale(name, sites.signed(name), numbers[0]))
    if kind == "normal":
        return numpyro.sample(name, dist.Normal(*numbers))
    if kind == "truncated-normal":
        loc, scale, low, high = numbers
        return numpyro.sample(name, dist.TruncatedNormal(loc, scale, low=low, high=high))
    raise ValueError(f"law parameter {name!r}: unknown prior {prior!r}")


def _signed_scale(name: str, signed_name: str, scale: float):
    """A half-normal scale sampled as ``|t|`` with ``t ~ Normal(0, scale)``: the same
    prior, but a density smooth through 0, where a log-transformed scale has a long
    left tail that mixes slowly (and where clean data put it). Returns ``t``."""
    signed = numpyro.sample(signed_name, dist.Normal(0.0, scale))
    numpyro.deterministic(name, jnp.abs(signed))
    return signed


def _centring(problem: Problem, n_exp: int, log_ratio=None):
    """Per-experiment centres ``(n_exp, 2)`` and precisions ``(n_exp, 2, 2)`` of log
    (K_v, K_z), estimated once per fit by
    :func:`~granular_hammer.inference.hierarchy.series_centres` (zero precision: the
    plain non-centred form). Where the problem carries a slope and ``log_ratio`` (log
    lambda/D) is sampled, each centre follows it linearly: a confined series' own
    (K_v, K_z) moves with the Janssen length (their posterior correlation is about
    0.96), so a centre fixed at the no-pooling ratio goes stale as the ratio moves. Any
    function of the other parameters is an exact change of variables here."""
    centre = jnp.asarray(problem.centre)
    if problem.centre_slope is not None and log_ratio is not None:
        centre = centre + jnp.asarray(problem.centre_slope) * (
            log_ratio - jnp.asarray(problem.centre_log_ratio))
    return centre, jnp.asarray(problem.centre_precision)


def _inverse_2x2(m):
    det = m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    adj = jnp.stack([jnp.stack([m[..., 1, 1], -m[..., 0, 1]], -1),
                     jnp.stack([-m[..., 1, 0], m[..., 0, 0]], -1)], -2)
    return adj / det[..., None, None]


def _cholesky_2x2(m):
    a = jnp.sqrt(m[..., 0, 0])
    b = m[..., 1, 0] / a
    c = jnp.sqrt(m[..., 1, 1] - b**2)
    zero = jnp.zeros_like(a)
    return jnp.stack([jnp.stack([a, zero], -1), jnp.stack([b, c], -1)], -2)


def _inverse_lower_2x2(lower):
    a, b, c = lower[..., 0, 0], lower[..., 1, 0], lower[..., 1, 1]
    zero = jnp.zeros_like(a)
    return jnp.stack([jnp.stack([1.0 / a, zero], -1), jnp.stack([-b / (a * c), 1.0 / c], -1)],
                     -2)


def _data_centred(name: str, mu, tau, centre, precision):
    """``x_e ~ Normal(mu, diag(tau)^2)`` (2-vectors: log K_v, log K_z of each
    experiment) sampled through ``u_e`` with ``x = m_post + D L u``.

    ``(m_post, D L L^T D)`` is the conditional posterior of ``x`` if one series'
    likelihood were the normal ``(centre, precision^-1)``: with ``D = diag(tau)``
    and ``M = I + D P D`` (``P`` the precision), ``m_post = mu + D M^-1 D P (centre -
    mu)`` and ``L L^T = M^-1`` (Cholesky). ``u``'s prior is the exact image of
    ``x``'s, ``Normal(-L^-1 M^-1 D P (centre - mu), L^-1 L^-T)``, so the model is the same for any
    centre and precision; they only shape the geometry. Where a series' likelihood
    is close to that normal, ``u``'s posterior is close to a standard normal for
    every tau: no funnel as tau -> 0 (``M -> I``: the non-centred form) and no narrow
    ridge when tau is large against what the series pins down (the centred form).
    Nothing is singular at tau = 0, and with signed spreads the density is smooth
    and symmetric under ``(tau, u) -> (-tau, -u)``. Returns ``x`` ``(n_exp, 2)``."""
    d = jnp.stack(jnp.broadcast_arrays(*tau), axis=-1)  # (2,) signed spreads
    m = jnp.eye(2) + d[:, None] * precision * d[None, :]  # I + D P D, (n_exp, 2, 2)
    m_inv = _inverse_2x2(m)
    lower = _cholesky_2x2(m_inv)
    lower_inv = _inverse_lower_2x2(lower)
    gain = jnp.einsum("eij,j,ejk->eik", m_inv, d, precision)  # M^-1 D P
    offset = jnp.einsum("eij,ej->ei", gain, centre - mu)  # M^-1 D P (centre - mu)
    loc = -jnp.einsum("eij,ej->ei", lower_inv, offset)
    u = numpyro.sample(name, dist.MultivariateNormal(loc, scale_tril=lower_inv))
    return mu + d * offset + d * jnp.einsum("eij,ej->ei", lower, u)


def _pooled_population(name: str, priors: Priors, tau, centre, precision):
    """The population means ``mu`` (log K_v, log K_z) sampled through ``eta`` with
    ``mu = m(tau) + G(tau) eta``: ``(m, G G^T)`` is the posterior of ``mu`` given the
    spreads if each series' likelihood were the normal ``(centre, precision^-1)``
    (:func:`_centring`): precision ``A = S0^-1 + sum_e (P_e^-1 + D^2)^-1`` with the
    prior's ``S0``, mean ``A^-1 (S0^-1 m0 + sum_e (P_e^-1 + D^2)^-1 centre_e)``.

    An exact change of variables: the factor adds the prior of ``mu`` and ``log det
    G`` and removes ``eta``'s own standard normal. It removes the funnel between a
    spread and its population mean: with few series and clean data the mean's sd
    grows with the spread (on four tubes the posterior's variance of log K_z was 25
    times the Laplace one at the mode, where the spreads vanish), while ``eta``'s
    stays near one for every spread. Both ``m`` and ``G`` depend on the spreads'
    squares only: the sign symmetries stay exact. Returns ``(log K_v, log K_z)``."""
    d2 = jnp.stack(jnp.broadcast_arrays(*tau), axis=-1) ** 2  # (2,)
    # (P^-1 + D^2)^-1 = (I + P D^2)^-1 P, defined where P is singular
    weights = jnp.einsum("eij,ejk->eik", _inverse_2x2(jnp.eye(2) + precision * d2), precision)
    prior_mean = jnp.array([priors.log_inertial[0], priors.log_friction[0]])
    prior_precision = jnp.array([priors.log_inertial[1], priors.log_friction[1]]) ** -2.0
    a = jnp.diag(prior_precision) + jnp.sum(weights, axis=0)
    b = prior_precision * prior_mean + jnp.einsum("eij,ej->i", weights, centre)
    a_inv = _inverse_2x2(a)
    g = _cholesky_2x2(a_inv)
    eta = numpyro.sample(name, dist.Normal(0.0, 1.0).expand([2]).to_event(1))
    mu = a_inv @ b + g @ eta
    numpyro.factor(f"{name}_jacobian",
                   dist.Normal(*priors.log_inertial).log_prob(mu[0])
                   + dist.Normal(*priors.log_friction).log_prob(mu[1])
                   + jnp.log(g[0, 0]) + jnp.log(g[1, 1])
                   - jnp.sum(dist.Normal(0.0, 1.0).log_prob(eta)))
    return mu[0], mu[1]


def campaign_model(problem: Problem, priors: Priors = Priors(),
                   pooling: Literal["partial", "complete", "none"] = "partial",
                   lambda_mode: Literal["janssen", "free"] = "janssen",
                   method: str = "closed_form", options: SolverOptions = SolverOptions(),
                   observed: bool = True, noise: Literal["measurement", "process"] = "measurement",
                   include_weight: bool = False, likelihood: bool = True,
                   friction_population: Literal["shared", "per-law"] = "shared"):
    """numpyro model of a campaign; see the module docstring. Laws with an extra
    parameter add one population-level site each (its name: ``K_p`` of lateral+tip,
    ``n`` of power and power+hardening, ``beta`` of the +hardening laws, and those of
    any registered law), under its prior (:meth:`Priors.law_prior`), shared by the
    experiments whose law owns it. ``friction_population="per-law"``: where the
    campaign has experiments under the Janssen-like law and under an open-bed law, the
    former scatter around their own population ``K_z_janssen`` (their K_z multiplies
    ``lambda^2 exp(z/lambda)``, the open beds' ``z^2``: not the same quantity), with the
    same spread ``tau_K_z``; otherwise the same as ``"shared"``. ``likelihood=False``:
    the prior alone, every latent site as with it (what a start point is read from,
    without tracing and compiling the solver). ``pooling``: see :data:`POOLINGS`."""
    if pooling not in POOLINGS:
        raise ValueError(f"unknown pooling {pooling!r}; use {', '.join(POOLINGS)}")
    n_exp = problem.depth.shape[0]
    lam_e, log_ratio = jnp.ones(n_exp), None
    if problem.any_confined:
        big_d = jnp.asarray(problem.containers)
        if lambda_mode == "janssen":
            ratio = numpyro.sample(sites.LAMBDA_OVER_D, dist.LogNormal(*priors.log_janssen_ratio))
            log_ratio = jnp.log(ratio)
            lam_c = numpyro.deterministic(sites.LAMBDA, ratio * big_d)
        elif lambda_mode == "free":
            with numpyro.plate("container", len(problem.containers)):
                lam_c = numpyro.sample(sites.LAMBDA, dist.LogNormal(
                    jnp.log(math.exp(priors.log_janssen_ratio[0]) * big_d),
                    priors.log_janssen_ratio[1]))
        else:
            raise ValueError(f"unknown lambda_mode {lambda_mode!r}; use janssen or free")
        lam_e = jnp.where(problem.confined, lam_c[jnp.maximum(problem.container_index, 0)], 1.0)
    if friction_population not in FRICTION_POPULATIONS:
        raise ValueError(f"unknown friction_population {friction_population!r}; use "
                         f"{' or '.join(FRICTION_POPULATIONS)}")
    split = pooling != "none" and splits_friction(problem, friction_population)
    data_centred = pooling == "partial" and problem.centre is not None
    if data_centred:
        # Data-centred: both spreads signed (smooth through 0, where clean data put
        # them); with one population, its means whitened by what the series say
        # (:func:`_pooled_population`: no funnel between a spread and its mean)
        tau_v = _signed_scale(sites.TAU_K_V, sites.TAU_K_V_SIGNED, priors.spread)
        tau_z = _signed_scale(sites.TAU_K_Z, sites.TAU_K_Z_SIGNED, priors.spread)
        centre, precision = _centring(problem, n_exp, log_ratio)
    if data_centred and not split:
        log_kv, log_kz = _pooled_population(sites.ETA_K, priors, (tau_v, tau_z), centre,
                                            precision)
        numpyro.deterministic(sites.LOG_K_V, log_kv)
        numpyro.deterministic(sites.LOG_K_Z, log_kz)
    else:
        log_kv = numpyro.sample(sites.LOG_K_V, dist.Normal(*priors.log_inertial))
        log_kz = numpyro.sample(sites.LOG_K_Z, dist.Normal(*priors.log_friction))
    kv = numpyro.deterministic(sites.K_V, jnp.exp(log_kv))
    kz = numpyro.deterministic(sites.K_Z, jnp.exp(log_kz))
    numpyro.deterministic(sites.RATIO, kv / kz)
    a, b = scaling_amplitudes(kv, kz)
    numpyro.deterministic(sites.A, a)
    numpyro.deterministic(sites.B, b)
    sigma = numpyro.sample(sites.NOISE, dist.LogNormal(*priors.log_noise))
    log_kz_mu = log_kz  # each experiment's population mean of log K_z
    if split:
        log_kz_j = numpyro.sample(sites.LOG_K_Z_JANSSEN, dist.Normal(*priors.log_friction))
        numpyro.deterministic(sites.K_Z_JANSSEN, jnp.exp(log_kz_j))
        log_kz_mu = jnp.where(problem.confined, log_kz_j, log_kz)
    if pooling == "none":
        # No pooling: each experiment's prefactors on their own, under the population
        # priors (used once per fit, for the centring constants of the hierarchy).
        with numpyro.plate("experiment", n_exp):
            kv_e = jnp.exp(numpyro.sample(sites.LOG_K_V_EXPERIMENT,
                                          dist.Normal(*priors.log_inertial)))
            kz_e = jnp.exp(numpyro.sample(sites.LOG_K_Z_EXPERIMENT,
                                          dist.Normal(*priors.log_friction)))
    elif data_centred:
        # each experiment's log K parameterised relative to its conditional posterior
        # (see :func:`_data_centred`): non-centred where the spread is small against
        # what one series pins down, centred where it is large.
        with numpyro.plate("experiment", n_exp):
            mu = jnp.stack(jnp.broadcast_arrays(log_kv, log_kz_mu), axis=-1)
            log_k_e = _data_centred(sites.EPS_K, mu, (tau_v, tau_z), centre, precision)
        kv_e, kz_e = jnp.exp(log_k_e[:, 0]), jnp.exp(log_k_e[:, 1])
    elif pooling == "partial":
        # Classic: K_z centred (pinned by each series when the preparations differ),
        # K_v non-centred with a signed spread (weakly identified per series: a
        # centred K_v with a vanishing spread is a funnel; on the replica (1 chain,
        # 40 + 40) centred K_v took 114 leapfrog steps per iteration, non-centred 69).
        tau_v = _signed_scale(sites.TAU_K_V, sites.TAU_K_V_SIGNED, priors.spread)
        tau_z = numpyro.sample(sites.TAU_K_Z, dist.HalfNormal(priors.spread))
        with numpyro.plate("experiment", n_exp):
            eps_v = numpyro.sample(sites.EPS_K_V, dist.Normal(0.0, 1.0))
            kz_e = jnp.exp(numpyro.sample(sites.LOG_K_Z_EXPERIMENT,
                                          dist.Normal(log_kz_mu, tau_z)))
        kv_e = jnp.exp(log_kv + tau_v * eps_v)
    else:
        kv_e = jnp.full(n_exp, kv)
        kz_e = jnp.broadcast_to(jnp.exp(log_kz_mu), (n_exp,))
    numpyro.deterministic(sites.K_V_EXPERIMENT, kv_e)
    numpyro.deterministic(sites.K_Z_EXPERIMENT, kz_e)
    experiments = problem.experiments
    numpyro.deterministic(sites.CROSSOVER_DEPTH, experiments.crossover_depth(kv_e, kz_e))
    numpyro.deterministic(sites.CROSSOVER_IMPACTS, experiments.crossover_impacts(kv_e, kz_e))
    numpyro.deterministic(sites.LAMBDA_EXPERIMENT, lam_e)
    population = {name: _law_parameter(name, priors.law_prior(name))
                  for name in problem.law_parameters}
    law_e = owned_values(jnp.asarray(problem.law), population) or None
    if noise == "process":
        # Signed, like tau_K_v: the filter depends on scatter**2 only.
        scatter = jnp.abs(_signed_scale(sites.SCATTER, sites.SCATTER_SIGNED,
                                        priors.increment_scatter))
        if not likelihood:
            return
        # lambda only where some law reads it: one forward-mode tangent less
        params = SeriesParameters(kv_e, kz_e, lam_e if problem.any_confined else None,
                                  jnp.full(n_exp, sigma), jnp.full(n_exp, scatter), law_e)
        log_lik = campaign_log_likelihood(params, experiments, problem.depth, problem.mask,
                                          problem.law_choice, method, options, include_weight)
        numpyro.factor(sites.DEPTH, jnp.sum(log_lik))
        return
    if noise != "measurement":
        raise ValueError(f"unknown noise model {noise!r}; use {' or '.join(NOISE_MODELS)}")
    if not likelihood:
        return
    depth = campaign_depths(SeriesParameters(kv_e, kz_e, lam_e, law_parameters=law_e),
                            experiments, problem.n_impacts, problem.law_choice, method,
                            options, include_weight)
    valid = jax.lax.stop_gradient(jnp.all(jnp.isfinite(depth), axis=1))
    ok = jnp.all(valid)
    # Double-where: never let a non-stopping impactor's inf depth reach the density.
    mean = jnp.where(valid[:, None] & problem.mask, depth, problem.depth)
    numpyro.deterministic(sites.DEPTH_MODEL, mean)
    numpyro.factor("impactor_stops", jnp.where(ok, 0.0, -jnp.inf))
    with numpyro.handlers.mask(mask=problem.mask):
        numpyro.sample(sites.DEPTH, dist.Normal(mean, sigma),
                       obs=problem.depth if observed else None)


@cached(maxsize=32)
def bound_model(priors: Priors = Priors(), pooling: str = "partial",
                lambda_mode: str = "janssen", method: str = "closed_form",
                noise: str = "process", observed: bool = True, include_weight: bool = False,
                friction_population: str = "shared"):
    """:func:`campaign_model` with everything but the data bound: ``model(problem)``.

    Cached, so that one configuration is one function object: compiled samplers
    and potentials (keyed on the function and the data's shapes) are reused.
    """
    return functools.partial(campaign_model, priors=priors, pooling=pooling,
                             lambda_mode=lambda_mode, method=method, options=SolverOptions(),
                             observed=observed, noise=noise, include_weight=include_weight,
                             friction_population=friction_population)


__all__ = ["FRICTION_POPULATIONS", "NOISE_MODELS", "POOLINGS", "Priors", "bound_model",
           "campaign_model", "splits_friction"]
