"""The impact chain shared by every one-impact solver: safeguard, scan, vmap.

A one-impact solver is a pure function
``(start_depth, experiment, prefactors, law, weight_factor) -> (rest_depth, solver_ok)``;
this module turns it into a series (``lax.scan`` over blows) and a campaign
(``vmap`` over experiments), and carries the flags that say whether the
impactor came to rest at all.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from granular_hammer.physics.array_types import Array
from granular_hammer.physics.laws import as_law, at_blow, can_stop
from granular_hammer.physics.parameters import Experiment, ImpactorCannotStopError, Prefactors
from granular_hammer.precision import require_float64

OneImpact = Callable[[Array, Experiment, Prefactors, Array, Array], tuple[Array, Array]]


class ImpactSeries(NamedTuple):
    """Rest depths after successive blows, with validity flags.

    Attributes:
        depth: z_N for N = 1..n [m] (``inf`` where the impactor never stops).
        came_to_rest: False where the bed cannot stop the impactor (pure drag, or
            weight larger than the resistance at rest) [bool].
        solver_succeeded: False where a numerical solve failed (step budget) [bool].
    """

    depth: Array
    came_to_rest: Array
    solver_succeeded: Array

    @property
    def valid(self) -> Array:
        """Both flags together, per series [bool]."""
        return self.came_to_rest & jnp.all(self.solver_succeeded, axis=-1)


def safeguard(experiment: Experiment, prefactors: Prefactors, law, include_weight: bool):
    """Flag a non-stopping impactor and return parameters that are safe to solve with.

    When the impactor cannot stop, the solve still runs (inside ``jit`` it must)
    with a unit friction prefactor and no weight, so that nothing turns into NaN;
    the caller replaces the result by ``inf`` and the flag says why.
    """
    stops = can_stop(experiment.initial_depth, experiment, prefactors, law, include_weight)
    safe = eqx.tree_at(lambda p: p.friction, prefactors,
                       jnp.where(stops, prefactors.friction, 1.0))
    weight_factor = jnp.where(stops, 1.0 if include_weight else 0.0, 0.0)
    return stops, safe, weight_factor


def as_arrays(tree):
    """Every float leaf of a parameter pytree as a float64 array.

    Passed through :func:`equinox.filter_jit`, Python floats would be static (one
    compilation per value); arrays are traced (one compilation per shape).
    """
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=float), tree)


def run_series(one_impact: OneImpact, experiment: Experiment, prefactors: Prefactors,
               n_impacts: int, law=0, include_weight: bool = False,
               increment_factors=None) -> ImpactSeries:
    """Chain ``n_impacts`` blows of one experiment with ``lax.scan`` (jit-compiled).

    ``increment_factors`` (shape ``(n_impacts,)``, optional) multiplies each blow's
    penetration increment: impact-to-impact scatter, whose effect accumulates.
    ``one_impact`` must be a stable function object (module level or cached): it is
    part of the compilation key.
    """
    require_float64("the impact chain")
    return _jit_series(one_impact, as_arrays(experiment), as_arrays(prefactors), n_impacts,
                       law, include_weight, increment_factors)


def _run_series(one_impact, experiment, prefactors, n_impacts, law, include_weight,
                increment_factors) -> ImpactSeries:
    law = as_law(law)
    stops, safe, weight_factor = safeguard(experiment, prefactors, law, include_weight)
    if increment_factors is None:
        increment_factors = jnp.ones(n_impacts)

    def _step(depth, inputs):
        factor, blow = inputs
        next_depth, ok = one_impact(depth, experiment, at_blow(safe, blow, law), law,
                                    weight_factor)
        next_depth = depth + factor * (next_depth - depth)
        return next_depth, (next_depth, ok)

    z0 = jnp.asarray(experiment.initial_depth, dtype=float)
    blows = jnp.arange(1, n_impacts + 1)
    _, (depths, solver_ok) = jax.lax.scan(_step, z0, (increment_factors, blows))
    depths = jnp.where(stops, depths, jnp.inf)
    return ImpactSeries(depths, stops, solver_ok)


def _broadcast_leading(tree, n: int):
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x, dtype=float), (n,)), tree)


def run_campaign(one_impact: OneImpact, experiments: Experiment, prefactors: Prefactors,
                 n_impacts: int, law=0, include_weight: bool = False,
                 increment_factors=None) -> ImpactSeries:
    """``vmap`` of :func:`run_series` over a batch of experiments (leading axis).

    ``prefactors`` may be shared (scalars) or per experiment (arrays of length
    n_experiments); ``law`` likewise; ``increment_factors`` has shape
    ``(n_experiments, n_impacts)``. Series shorter than ``n_impacts`` are
    handled by the caller with a mask.
    """
    require_float64("the impact chain")
    n = jnp.shape(experiments.impactor_diameter)[0]
    experiments = _broadcast_leading(experiments, n)
    prefactors = _broadcast_leading(prefactors, n)
    law = as_law(law, n)
    if increment_factors is None:
        increment_factors = jnp.ones((n, n_impacts))
    return _jit_campaign(one_impact, experiments, prefactors, n_impacts, law,
                         include_weight, increment_factors)


@eqx.filter_jit
def _jit_series(one_impact, experiment, prefactors, n_impacts, law, include_weight,
                increment_factors):
    return _run_series(one_impact, experiment, prefactors, n_impacts, law,
                       include_weight, increment_factors)


@eqx.filter_jit
def _jit_campaign(one_impact, experiments, prefactors, n_impacts, law, include_weight,
                  increment_factors):
    return jax.vmap(
        lambda e, p, c, f: _run_series(one_impact, e, p, n_impacts, c, include_weight, f)
    )(experiments, prefactors, law, increment_factors)


def check_series(series: ImpactSeries) -> ImpactSeries:
    """Raise a clear error in eager use when a series is not valid; no-op under ``jit``."""
    if isinstance(series.came_to_rest, jax.core.Tracer):
        return series
    if not bool(jnp.all(series.came_to_rest)):
        raise ImpactorCannotStopError(
            "the impactor never comes to rest: the quasi-static resistance at the initial "
            "depth does not exceed the weight (or K_z = K_p = 0, pure inertial drag only "
            "slows it exponentially); increase K_z or the initial depth, or leave the "
            "weight out")
    if not bool(jnp.all(series.solver_succeeded)):
        raise RuntimeError(
            "a one-blow solve failed on at least one impact: the ODE solver's step budget "
            "(raise SolverOptions.max_steps or loosen the tolerances), or the closed form's "
            "precision at very weak drag (K_v of a few 1e-3 and below: use "
            "method='quadrature')")
    return series


__all__ = ["ImpactSeries", "as_arrays", "check_series", "run_campaign", "run_series", "safeguard"]
