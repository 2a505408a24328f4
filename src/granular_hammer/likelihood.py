"""Campaign depths as a function of per-experiment prefactors, with a fast gradient.

Inference needs the gradient of a scalar (the log density) with respect to a
few prefactors per experiment (K_v, K_z, lambda). Reverse mode through a long
``scan`` of ODE steps stores every intermediate and is slow on CPU; forward mode
with three tangents per experiment costs a small multiple of one forward solve.
:func:`campaign_depths` therefore computes the depths *and* their Jacobian with
respect to the local prefactors in one forward-mode pass (``jax.jacfwd``,
vectorised over experiments) and exposes the result through a ``custom_vjp``, so
that ``jax.grad`` of anything built on top (priors, hierarchy, likelihood) is the
cheap product of that Jacobian with the cotangent.
"""

from __future__ import annotations

from functools import partial

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from granular_hammer.model import SolverOptions, impact_series
from granular_hammer.params import Experiment, Prefactors


def _series(local, experiment, n_impacts, confined, method, options):
    prefactors = Prefactors(local[0], local[1], local[2])
    series = impact_series(experiment, prefactors, n_impacts, confined, options, method,
                           check=False)
    # A failed series (never stops, or solver failure) is all inf: one flag to read.
    return jnp.where(series.valid, series.depth, jnp.inf)


def forward_mode_options(options: SolverOptions) -> SolverOptions:
    """The same solve, set up for forward-mode autodiff: diffrax's Runge-Kutta stage
    loop as a plain ``lax`` loop (its default checkpointed loop is reverse-only) and
    the ``ForwardMode`` adjoint for ``diffeqsolve``."""
    solver = options.solver
    if hasattr(solver, "scan_kind"):
        solver = eqx.tree_at(lambda s: s.scan_kind, solver, "lax",
                             is_leaf=lambda x: x is None)
    return eqx.tree_at(lambda o: (o.solver, o.adjoint), options,
                       (solver, diffrax.ForwardMode()))


def _depths_and_jacobian(local, experiments, n_impacts, confined, method, options):
    options = forward_mode_options(options)

    def one(loc, exp, conf):
        def with_value(p):
            depth = _series(p, exp, n_impacts, conf, method, options)
            return depth, depth

        jac, depth = jax.jacfwd(with_value, has_aux=True)(loc)
        return depth, jac

    return jax.vmap(one)(local, experiments, confined)


def campaign_depths(local, experiments: Experiment, n_impacts: int, confined,
                    method: str = "diffrax", options: SolverOptions = SolverOptions()):
    """Depths ``(n_experiments, n_impacts)`` [m]; a whole row is ``inf`` where the
    impactor never stops or the solver failed.

    Args:
        local: ``(n_experiments, 3)`` array of K_v, K_z, lambda [m] per experiment
            (lambda is ignored where ``confined`` is False).
        experiments: batched set-ups.
        n_impacts: blows to simulate (static).
        confined: ``(n_experiments,)`` bool.
        method, options: solver choice (static).

    Differentiable in reverse mode with respect to ``local`` (and only ``local``).
    Compiled once per shape (numpyro traces models eagerly: without ``jit`` each
    trace would compile the scan again).
    """
    return _jit_campaign_depths(local, experiments, n_impacts, confined, method, options)


@eqx.filter_jit
def _jit_campaign_depths(local, experiments, n_impacts, confined, method, options):
    return _campaign_depths(local, experiments, n_impacts, confined, method, options)


@partial(jax.custom_vjp, nondiff_argnums=(2, 4, 5))
def _campaign_depths(local, experiments, n_impacts, confined, method, options):
    def one(loc, exp, conf):
        return _series(loc, exp, n_impacts, conf, method, options)

    return jax.vmap(one)(local, experiments, confined)


def _fwd(local, experiments, n_impacts, confined, method, options):
    depth, jac = _depths_and_jacobian(local, experiments, n_impacts, confined, method, options)
    # Non-finite depths (impactor never stops) carry no gradient.
    jac = jnp.where(jnp.isfinite(depth)[..., None], jac, 0.0)
    return depth, (jac, experiments, confined)


def _bwd(n_impacts, method, options, residuals, depth_bar):
    jac, experiments, confined = residuals
    local_bar = jnp.einsum("en,enk->ek", depth_bar, jac)
    experiments_bar = jax.tree.map(jnp.zeros_like, experiments)
    confined_bar = None if confined is None else jnp.zeros(jnp.shape(confined), dtype=jax.dtypes.float0)
    return local_bar, experiments_bar, confined_bar


_campaign_depths.defvjp(_fwd, _bwd)

__all__ = ["campaign_depths"]
