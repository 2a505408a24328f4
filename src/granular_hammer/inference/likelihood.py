"""The campaign's two likelihoods, with one fast gradient mechanism.

* **measurement noise**: :func:`campaign_depths`, the model's depths per experiment,
  around which the photos scatter independently (the Gaussian is in the numpyro
  model);
* **process noise**: :func:`campaign_log_likelihood`, the extended Kalman filter of
  :mod:`granular_hammer.inference.kalman` per experiment.

Inference needs the gradient of a scalar (the log density) with respect to a few
parameters per experiment. Reverse mode through a long ``scan`` of blows stores
every intermediate and is slow on CPU; forward mode with a handful of tangents per
experiment costs a small multiple of one forward pass. :func:`forward_mode_vjp`
therefore computes each experiment's output *and* its Jacobian with respect to that
experiment's parameters in one forward-mode pass (``jax.jacfwd``, ``vmap`` over
experiments) and exposes the result through a ``custom_vjp``: ``jax.grad`` of
anything built on top (priors, hierarchy) is the cheap product of that Jacobian
with the cotangent. Both likelihoods use it; it is written once, here.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from granular_hammer.caches import cached
from granular_hammer.inference.kalman import SeriesParameters, series_log_likelihood
from granular_hammer.physics.laws import as_law
from granular_hammer.physics.ode import SolverOptions, forward_mode_options, impact_series
from granular_hammer.physics.parameters import Experiment


def _zero_cotangent(x):
    x = jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.inexact):
        return jnp.zeros_like(x)
    return np.zeros(x.shape, dtype=jax.dtypes.float0)


def forward_mode_vjp(per_experiment):
    """``vmap`` of ``per_experiment(params, data) -> output`` over a leading experiment
    axis, reverse-mode differentiable in ``params`` (only) through the forward-mode
    Jacobian of each experiment. Where an output is not finite (an impactor that
    never stops), its row of the Jacobian is zero: it carries no gradient."""

    def with_jacobian(params, data):
        def f(p):
            out = per_experiment(p, data)
            return out, out

        jac, out = jax.jacfwd(f, has_aux=True)(params)
        finite = jnp.isfinite(out)
        jac = jax.tree.map(
            lambda j: jnp.where(finite.reshape(finite.shape + (1,) * (j.ndim - finite.ndim)),
                                j, 0.0), jac)
        return out, jac

    @jax.custom_vjp
    def batched(params, data):
        return jax.vmap(per_experiment)(params, data)

    def fwd(params, data):
        out, jac = jax.vmap(with_jacobian)(params, data)
        return out, (jac, data)

    def bwd(residuals, out_bar):
        jac, data = residuals
        k = out_bar.ndim

        def contract(j):  # j: (experiments, *output, *parameter leaf)
            return jnp.einsum(out_bar, list(range(k)), j, list(range(j.ndim)),
                              [0] + list(range(k, j.ndim)))

        return jax.tree.map(contract, jac), jax.tree.map(_zero_cotangent, data)

    batched.defvjp(fwd, bwd)
    return batched


def _per_experiment(params, n: int):
    """Every leaf of a parameter pytree with one value per experiment (a shared scalar,
    such as an unused tip prefactor, is broadcast)."""
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x, dtype=float), (n,)), params)


# Measurement noise ----------------------------------------------------------------

@cached(maxsize=32)
def _depths(n_impacts: int, method: str, options: SolverOptions, include_weight: bool):
    forward = forward_mode_options(options)

    def per_experiment(params, data):
        experiment, law = data
        series = impact_series(experiment, params.prefactors, n_impacts, law, forward, method,
                               check=False, include_weight=include_weight)
        # A failed series (never stops, or solver failure) is all inf: one flag to read.
        return jnp.where(series.valid, series.depth, jnp.inf)

    return forward_mode_vjp(per_experiment)


def campaign_depths(params: SeriesParameters, experiments: Experiment, n_impacts: int, law,
                    method: str = "diffrax", options: SolverOptions = SolverOptions(),
                    include_weight: bool = False):
    """Depths ``(n_experiments, n_impacts)`` [m]; a whole row is ``inf`` where the
    impactor never stops or the solver failed.

    Args:
        params: per-experiment :class:`SeriesParameters` (arrays of length n_experiments;
            lambda is ignored where the law does not use it; noise and scatter unused).
        experiments: batched set-ups.
        n_impacts: blows to simulate (static).
        law: ``(n_experiments,)`` friction-law indices.
        method, options: solver choice (static); ``include_weight``: add ``m g``.

    Differentiable in reverse mode with respect to ``params`` (and only those).
    Compiled once per shape (numpyro traces models eagerly: without ``jit`` each
    trace would compile the scan again).
    """
    n = jnp.shape(experiments.impactor_diameter)[0]
    return _jit_depths(_per_experiment(params, n), experiments,
                       as_law(law, n), n_impacts, method,
                       options, include_weight)


@eqx.filter_jit
def _jit_depths(params, experiments, law, n_impacts, method, options, include_weight):
    return _depths(n_impacts, method, options, include_weight)(params, (experiments, law))


# Process noise (Kalman filter) -----------------------------------------------------

@cached(maxsize=32)
def _filter(method: str, options: SolverOptions, include_weight: bool):
    forward = forward_mode_options(options)

    def per_experiment(params, data):
        experiment, depth, mask, law = data
        return series_log_likelihood(params, experiment, depth, mask, law, method, forward,
                                     include_weight)

    return forward_mode_vjp(per_experiment)


def campaign_log_likelihood(params: SeriesParameters, experiments: Experiment, depth, mask,
                            law, method: str = "closed_form",
                            options: SolverOptions = SolverOptions(),
                            include_weight: bool = False):
    """Per-experiment EKF log-likelihoods ``(n_experiments,)`` [nats]; ``params`` holds
    one value per experiment in each field (see :class:`SeriesParameters`).
    Reverse-mode differentiable with respect to ``params``; compiled once per shape."""
    n = jnp.shape(depth)[0]
    return _jit_filter(_per_experiment(params, n), experiments, depth, mask,
                       as_law(law, n), method, options,
                       include_weight)


@eqx.filter_jit
def _jit_filter(params, experiments, depth, mask, law, method, options, include_weight):
    return _filter(method, options, include_weight)(params, (experiments, depth, mask, law))


__all__ = ["SeriesParameters", "campaign_depths", "campaign_log_likelihood", "forward_mode_vjp"]
