"""Impact-to-impact scatter as a state-space model, marginalised by a scalar
extended Kalman filter.

Each blow's increment is multiplied by ``exp(eta)``, ``eta ~ N(0, s^2)``
(grain-scale randomness that accumulates along a series), and each photo adds
independent Gaussian error of sd ``sigma``. With the latent depth as the state,
the filter propagates mean and variance through the one-impact map ``f`` and
its derivative ``f'(z)`` (returned with the root by the closed form, by ``jax.jvp``
of the ODE solver otherwise):

    mean:      m- = m + c1 (f(m) - m),          c1 = E[e^eta] = exp(s^2 / 2)
    variance:  P- = (1 + c1 (f'(m) - 1))^2 P + c2 (f(m) - m)^2,   c2 = Var[e^eta]

then conditions on the measured depth where there is one (mask), and sums the
log densities of the innovations. ``s = 0`` recovers the measurement-only model.
The gradient with respect to the per-experiment parameters is computed in forward
mode (five tangents) and exposed through a ``custom_vjp``, as in
:mod:`granular_hammer.likelihood`.

Why a filter rather than sampling the latent depths (non-centred ``eta``): the
latent route adds one variable per blow (1200 for a 12 x 100 campaign, against 4
to 30 parameters here) and a funnel between ``s`` and the ``eta`` as ``s -> 0``,
which is where real data often sit; NUTS would need far more leapfrog steps per
iteration in far more dimensions. The filter's approximations (linearising the
one-blow map, a Gaussian in place of the log-normal factor) cost 0.02 nats or less
against a 200 000-sample Monte Carlo marginal for ``s`` up to 0.1
(tests/test_process_noise.py), and the simulation-based calibration finds its
intervals at their nominal coverage (benchmarks/README.md). The latent route was
not implemented; it stays the reference to build if ``s`` of 0.3 or more (where
the linearisation is least safe) turn out to matter.
"""

from __future__ import annotations

import math
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp

from granular_hammer.chain import safeguard
from granular_hammer.closed_form import impact_coefficients, rest_depth_and_slope
from granular_hammer.likelihood import forward_mode_options
from granular_hammer.model import SolverOptions, _one_impact_solver
from granular_hammer.params import Experiment, Prefactors


def series_log_likelihood(theta, experiment: Experiment, depth, mask, confined,
                          method: str = "closed_form", options: SolverOptions = SolverOptions()):
    """EKF log-likelihood of one measured series [nats]; see :func:`innovation_log_densities`."""
    per_impact = innovation_log_densities(theta, experiment, depth, mask, confined, method,
                                          options)
    return jnp.sum(per_impact)


def innovation_log_densities(theta, experiment: Experiment, depth, mask, confined,
                             method: str = "closed_form",
                             options: SolverOptions = SolverOptions()):
    """Log density of each measured depth given the earlier ones (0 where missing;
    ``-inf`` everywhere if the impactor cannot stop, NaN where a solve failed).

    Args:
        theta: ``(5,)``: K_v, K_z, lambda [m], sigma [m] (photo error), s (log-sd of
            the increment factor).
        experiment: the set-up (scalars).
        depth, mask: ``(n_impacts,)`` measured depths [m] and where they exist.
        confined: use the Janssen-like law.
    """
    kv, kz, lam, sigma, scatter = theta
    prefactors = Prefactors(kv, kz, lam)
    stops, safe, weight_factor = safeguard(experiment, prefactors, confined,
                                           options.include_weight)
    c1 = jnp.exp(0.5 * scatter**2)
    c2 = jnp.expm1(scatter**2) * jnp.exp(scatter**2)
    if method == "closed_form":
        # The root and its slope in one call, with the blow's coefficients computed
        # once per series: 3-4x faster than differentiating the generic solver twice.
        coefficients = impact_coefficients(experiment, safe, confined, weight_factor)

        def rest_and_slope(z):
            nxt, slope, converged = rest_depth_and_slope(z, coefficients)
            return nxt, slope, jax.lax.stop_gradient(converged) > 0.5
    else:
        options = forward_mode_options(options)  # the filter takes f'(z) by forward mode
        one_impact = _one_impact_solver(method, options)

        def rest_and_slope(z):
            def rest(x):
                return one_impact(x, experiment, safe, confined, weight_factor)

            nxt, slope, ok = jax.jvp(rest, (z,), (jnp.ones_like(z),), has_aux=True)
            return nxt, slope, ok

    def step(carry, data):
        mean, var = carry
        y, observed = data
        nxt, slope, solved = rest_and_slope(mean)
        increment = nxt - mean
        mean_p = mean + c1 * increment
        var_p = (1.0 + c1 * (slope - 1.0)) ** 2 * var + c2 * increment**2
        innovation_var = var_p + sigma**2
        residual = y - mean_p
        log_density = -0.5 * (residual**2 / innovation_var + jnp.log(innovation_var)
                              + math.log(2 * math.pi))
        gain = var_p / innovation_var
        mean = jnp.where(observed, mean_p + gain * residual, mean_p)
        var = jnp.where(observed, (1.0 - gain) * var_p, var_p)
        # A failed solve (Newton or the ODE step budget), measured blow or not, makes
        # the density NaN: the sampler rejects the point and counts it as divergent.
        return (mean, var), jnp.where(solved, jnp.where(observed, log_density, 0.0), jnp.nan)

    z0 = jnp.asarray(experiment.initial_depth, dtype=float)
    _, per_impact = jax.lax.scan(step, (z0, jnp.zeros_like(z0)), (depth, mask))
    return jnp.where(stops, per_impact, -jnp.inf)


def _value_and_grad(theta, experiment, depth, mask, confined, method, options):
    options = forward_mode_options(options)

    def f(t):
        value = series_log_likelihood(t, experiment, depth, mask, confined, method, options)
        return value, value

    grad, value = jax.jacfwd(f, has_aux=True)(theta)
    return value, jnp.where(jnp.isfinite(value), grad, 0.0)


def campaign_log_likelihood(theta, experiments, depth, mask, confined,
                            method: str = "closed_form",
                            options: SolverOptions = SolverOptions()):
    """Per-experiment EKF log-likelihoods ``(n_experiments,)``; ``theta`` is
    ``(n_experiments, 5)`` (see :func:`series_log_likelihood`). Reverse-mode
    differentiable with respect to ``theta``; compiled once per shape."""
    return _jit_campaign_log_likelihood(theta, experiments, depth, mask, confined, method,
                                        options)


@eqx.filter_jit
def _jit_campaign_log_likelihood(theta, experiments, depth, mask, confined, method, options):
    return _campaign_log_likelihood(theta, experiments, depth, mask, confined, method, options)


@partial(jax.custom_vjp, nondiff_argnums=(5, 6))
def _campaign_log_likelihood(theta, experiments, depth, mask, confined, method, options):
    return jax.vmap(lambda t, e, d, k, c: series_log_likelihood(t, e, d, k, c, method, options))(
        theta, experiments, depth, mask, confined)


def _fwd(theta, experiments, depth, mask, confined, method, options):
    value, grad = jax.vmap(
        lambda t, e, d, k, c: _value_and_grad(t, e, d, k, c, method, options))(
        theta, experiments, depth, mask, confined)
    return value, (grad, experiments, depth, mask, confined)


def _bwd(method, options, residuals, value_bar):
    grad, experiments, depth, mask, confined = residuals
    zeros = jax.tree.map(jnp.zeros_like, (experiments, depth))
    return (value_bar[:, None] * grad, zeros[0], zeros[1],
            jnp.zeros(jnp.shape(mask), dtype=jax.dtypes.float0),
            jnp.zeros(jnp.shape(confined), dtype=jax.dtypes.float0))


_campaign_log_likelihood.defvjp(_fwd, _bwd)

__all__ = ["campaign_log_likelihood", "innovation_log_densities", "series_log_likelihood"]
