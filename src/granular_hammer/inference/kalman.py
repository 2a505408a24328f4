"""Impact-to-impact scatter as a state-space model, marginalised by a scalar
extended Kalman filter.

Each blow's increment is multiplied by ``exp(eta)``, ``eta ~ N(0, s^2)``
(grain-scale randomness that accumulates along a series; the factor's median is one,
its mean ``exp(s^2 / 2)``: the convention and what the other one does to K_z are in
the docs' conventions page), and each photo adds
independent Gaussian error of sd ``sigma``. With the latent depth as the state,
the filter propagates mean and variance through the one-impact map ``f`` and
its derivative ``f'(z)`` (returned with the root by the closed form, by ``jax.jvp``
of the ODE solver otherwise):

    mean:      m- = m + c1 (f(m) - m),          c1 = E[e^eta] = exp(s^2 / 2)
    variance:  P- = (1 + c1 (f'(m) - 1))^2 P + c2 (f(m) - m)^2,   c2 = Var[e^eta]

then conditions on the measured depth where there is one (mask), and sums the
log densities of the innovations. ``f`` is the map of blow ``N``: it depends on ``N``
only through the history term ``N^beta`` of the lateral+hardening law, which scales
the friction coefficient of that blow. ``s = 0`` recovers the measurement-only model.
:mod:`granular_hammer.inference.likelihood` batches it over a campaign with a
forward-mode gradient.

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
from typing import NamedTuple

import jax
import jax.numpy as jnp

from granular_hammer.physics.closed_form import (
    impact_coefficients,
    rest_depth_and_slope,
    slope_at_rest,
)
from granular_hammer.physics.impacts import safeguard
from granular_hammer.physics.laws import at_blow, hardening_factor, may_harden
from granular_hammer.physics.ode import SolverOptions, forward_mode_options, one_impact_solver
from granular_hammer.physics.parameters import Experiment, Prefactors


class SeriesParameters(NamedTuple):
    """The parameters of one series (scalars; one value per experiment when batched).

    A pytree whose ``None`` fields are absent, not zero-filled: the likelihoods take
    their forward-mode Jacobian with respect to every leaf, so a model without a law
    parameter pays nothing for it.

    Attributes:
        inertial: K_v [-].
        friction: K_z [-].
        janssen_length: lambda [m] (ignored by laws that do not use it; None: no
            experiment uses it, and the Jacobian has one column less).
        noise: sd of the photo error sigma [m] (the filter's; unused by the
            measurement-noise depths).
        scatter: log-sd s of each blow's increment factor [-] (None: 0).
        law_parameters: the law parameters the fit has, by name (``K_p``, ``n``,
            ``beta``, ...: :data:`granular_hammer.law_table.PARAMETERS`), each at its
            neutral value on an experiment whose law does not own it; one absent is
            neutral everywhere (None: none).
    """

    inertial: jnp.ndarray
    friction: jnp.ndarray
    janssen_length: jnp.ndarray | None
    noise: jnp.ndarray | None = None
    scatter: jnp.ndarray | None = None
    law_parameters: dict | None = None

    @property
    def prefactors(self) -> Prefactors:
        return Prefactors(self.inertial, self.friction,
                          1.0 if self.janssen_length is None else self.janssen_length,
                          dict(self.law_parameters or {}))


def series_log_likelihood(params: SeriesParameters, experiment: Experiment, depth, mask, law,
                          method: str = "closed_form", options: SolverOptions = SolverOptions(),
                          include_weight: bool = False):
    """EKF log-likelihood of one measured series [nats]; see :func:`innovation_log_densities`."""
    return jnp.sum(innovation_log_densities(params, experiment, depth, mask, law, method,
                                            options, include_weight))


def innovation_log_densities(params: SeriesParameters, experiment: Experiment, depth, mask,
                             law, method: str = "closed_form",
                             options: SolverOptions = SolverOptions(),
                             include_weight: bool = False):
    """Log density of each measured depth given the earlier ones (0 where missing;
    ``-inf`` everywhere if the impactor cannot stop, NaN where a solve failed).

    Args:
        params: :class:`SeriesParameters` of the series.
        experiment: the set-up (scalars).
        depth, mask: ``(n_impacts,)`` measured depths [m] and where they exist.
        law: index of the friction law (:data:`~granular_hammer.physics.laws.LAWS`).
        method, options: one-blow solver; ``include_weight``: add ``m g``.
    """
    sigma = params.noise
    scatter = 0.0 if params.scatter is None else params.scatter
    stops, safe, weight_factor = safeguard(experiment, params.prefactors, law, include_weight)
    c1 = jnp.exp(0.5 * scatter**2)
    c2 = jnp.expm1(scatter**2) * jnp.exp(scatter**2)
    if method in ("closed_form", "quadrature"):
        # The root and its slope in one call, with the blow's coefficients computed
        # once per series: 3-4x faster than differentiating the generic solver twice.
        coefficients = impact_coefficients(experiment, safe, law, weight_factor)
        quadrature = method == "quadrature"

        def rest_and_slope(z, blow):
            # friction linear in K_z: the history term scales one coefficient
            c = coefficients if not may_harden(law) else coefficients._replace(
                friction=coefficients.friction * hardening_factor(blow, safe, law))
            nxt, slope, converged = rest_depth_and_slope(z, c, quadrature)
            return nxt, slope, jax.lax.stop_gradient(converged) > 0.5
    else:
        # The rest depth from the ODE; its slope from the equation itself (linear in
        # v^2 for every law, closed_form.slope_at_rest): the solver is differentiated
        # once, by the likelihood's Jacobian, not a second time for f'(z).
        one_impact = one_impact_solver(method, forward_mode_options(options))

        def rest_and_slope(z, blow):
            now = at_blow(safe, blow, law)
            nxt, ok = one_impact(z, experiment, now, law, weight_factor)
            return nxt, slope_at_rest(nxt, z, experiment, now, law, weight_factor), ok

    def step(carry, data):
        mean, var = carry
        y, observed, blow = data
        nxt, slope, solved = rest_and_slope(mean, blow)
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
    blows = jnp.arange(1, jnp.shape(depth)[0] + 1)
    _, per_impact = jax.lax.scan(step, (z0, jnp.zeros_like(z0)), (depth, mask, blows))
    return jnp.where(stops, per_impact, -jnp.inf)


__all__ = ["SeriesParameters", "innovation_log_densities", "series_log_likelihood"]
