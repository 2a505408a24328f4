"""Where a fit starts: the prior's bulk, exactly where the prior has a formula for
its median, as an unconstrained point compiled once per model.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from numpyro.infer import init_to_median

from granular_hammer.inference.model import campaign_model
from granular_hammer.inference.problem import Problem


def exact_median(fn):
    """The median of the model's prior distributions where it has a formula (None
    otherwise)."""
    import numpyro.distributions as dist

    if isinstance(fn, (dist.ExpandedDistribution, dist.Independent)):
        inner = exact_median(fn.base_dist)
        return None if inner is None else jnp.broadcast_to(inner, fn.shape())
    if isinstance(fn, (dist.Normal, dist.MultivariateNormal)):
        return jnp.broadcast_to(fn.loc, fn.shape())
    if isinstance(fn, dist.LogNormal):
        return jnp.broadcast_to(jnp.exp(fn.loc), fn.shape())
    if isinstance(fn, dist.HalfNormal):
        return jnp.broadcast_to(0.6744897501960817 * fn.scale, fn.shape())
    return None


def init_to_prior_bulk(site=None):
    """numpyro init strategy: prior medians, exact where the distribution has a
    formula for its median (normal, log-normal, half-normal, multivariate normal:
    every site of the campaign model but the power law's exponent), numpyro's median
    of 15 prior draws otherwise; except that a signed scale starts at half its prior
    sd instead of its median 0, where its gradient vanishes by symmetry and the mode
    search would never leave it (a spread of exactly zero). Exact medians make the
    start independent of the seed and keep random-number generation out of the
    compiled start (its compilation took 0.7-0.9 s per model)."""
    if site is None:
        return functools.partial(init_to_prior_bulk)  # numpyro expects a partial
    if site["type"] == "sample" and not site["is_observed"]:
        fn = site["fn"]
        if site["name"].endswith("_signed"):
            return jnp.broadcast_to(0.5 * fn.scale, fn.shape())
        median = exact_median(fn)
        if median is not None:
            return median
    return init_to_median(site)


def prior_only(model):
    """The campaign model without its likelihood (the same latent sites and
    deterministics, in the same order; the measurement-noise model also lacks its
    ``depth_model``), or None for a model that has no such switch."""
    if isinstance(model, functools.partial) and model.func is campaign_model:
        return functools.partial(model.func, *model.args,
                                 **{**model.keywords, "likelihood": False})
    return None


START_SEED = 0
"""The start's random key (numpyro's ``initialize_model`` with ``PRNGKey(0)``): only the
power law's exponent, whose prior has no formula for its median, draws from it. The
start is the same whatever the sampler's seed, so one compiled potential serves every
seed."""


def start_function(model):
    """``start(data)``: the unconstrained start of every latent sample site
    (:func:`init_to_prior_bulk`), as numpyro's ``initialize_model`` finds it on its
    first try with ``PRNGKey(START_SEED)``, but compiled: eagerly, ``initialize_model``
    ran the model op by op (about 170 small compilations, 5-16 s per fit); compiled,
    the likelihood is dead code. A function of the data, not a constant of the cached potential: the
    data-centred prior of ``eps_K`` depends on each data set's centres (a start
    cached from the first data set of a shape sent a later fit's mode search to a
    bad point, and its warm-up to the tree-depth limit)."""
    from numpyro.distributions import biject_to
    from numpyro.handlers import seed as seeded
    from numpyro.handlers import substitute, trace

    from granular_hammer.compile_cache import identity, stored_jit

    model = prior_only(model) or model

    @functools.partial(stored_jit, name="start", origin=identity(model))
    def start(data):
        # initialize_model's first key
        key = jax.random.split(jax.random.PRNGKey(START_SEED))[1]
        model_trace = trace(substitute(seeded(model, key), substitute_fn=init_to_prior_bulk())
                            ).get_trace(data)
        return {name: biject_to(site["fn"].support).inv(site["value"])
                for name, site in model_trace.items()
                if site["type"] == "sample" and not site["is_observed"]
                and not site["fn"].support.is_discrete}

    return start


def unconstrained_start(model, problem: Problem) -> dict:
    """The start of every latent site on ``problem`` (see :func:`start_function`)."""
    return start_function(model)(problem)


__all__ = ["START_SEED", "exact_median", "init_to_prior_bulk", "prior_only", "start_function",
           "unconstrained_start"]
