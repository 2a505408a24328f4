"""Spread a batch of experiments (or posterior draws, or a design sweep) over devices.

The campaign model is a ``vmap`` over experiments, so the experiment axis is
embarrassingly parallel. :func:`sharded_campaign_series` pads the batch to a multiple
of the device count, places it with a :class:`jax.sharding.NamedSharding` over a
one-axis mesh, and lets XLA partition the compiled program (no ``pmap``, no code
change in the model). On one host the devices are its GPUs, or CPU devices made with
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (set before JAX starts);
across hosts, call :func:`jax.distributed.initialize` first and the same mesh spans
every process's devices.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from granular_hammer.devices import AXIS, batch_mesh
from granular_hammer.physics.impacts import ImpactSeries, as_arrays
from granular_hammer.physics.ode import SolverOptions, campaign_series
from granular_hammer.physics.parameters import Experiment, Prefactors


def _pad(x, n: int):
    x = jnp.asarray(x)
    if x.ndim == 0 or x.shape[0] == n:
        return x
    extra = n - x.shape[0]
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)], axis=0)


def sharded_campaign_series(experiments: Experiment, prefactors: Prefactors, n_impacts: int,
                            law=0, options: SolverOptions = SolverOptions(),
                            method: str = "closed_form", increment_factors=None,
                            mesh: Mesh | None = None,
                            include_weight: bool = False) -> ImpactSeries:
    """:func:`granular_hammer.physics.ode.campaign_series` with the batch axis sharded.

    Same arguments and result (``(n_experiments, n_impacts)``, gathered to the
    caller's shape); ``prefactors`` may be shared scalars or per experiment.
    """
    mesh = batch_mesh() if mesh is None else mesh
    n_devices = mesh.devices.size
    experiments, prefactors = as_arrays(experiments), as_arrays(prefactors)
    n = int(jnp.shape(experiments.impactor_diameter)[0])
    padded = -(-n // n_devices) * n_devices
    batched = NamedSharding(mesh, PartitionSpec(AXIS))
    replicated = NamedSharding(mesh, PartitionSpec())

    def place(x):
        x = _pad(x, padded)
        return jax.device_put(x, batched if x.ndim and x.shape[0] == padded else replicated)

    experiments = jax.tree.map(place, experiments)
    prefactors = jax.tree.map(place, prefactors)
    law = place(jnp.broadcast_to(jnp.asarray(law, dtype=int), (n,)))
    if increment_factors is not None:
        increment_factors = place(increment_factors)
    series = campaign_series(experiments, prefactors, n_impacts, law, options, method,
                             increment_factors, include_weight)
    return jax.tree.map(lambda x: x[:n], series)


__all__ = ["batch_mesh", "sharded_campaign_series"]
