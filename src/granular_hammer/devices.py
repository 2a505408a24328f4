"""Devices: how many, and the one mesh that spreads a batch over them.

A campaign, a set of posterior draws or a design sweep is a batch of independent
rows; :func:`batch_mesh` is the one-axis mesh (axis :data:`AXIS`) that every
sharded computation of the package uses. On one host the devices are its GPUs, or
CPU devices made by :func:`use_host_devices` (before JAX starts its CPU backend);
across hosts, call :func:`jax.distributed.initialize` first and the same mesh spans
every process's devices.
"""

from __future__ import annotations

AXIS = "batch"


def use_host_devices(n: int) -> None:
    """Ask for ``n`` CPU devices (one per parallel chain); only effective before JAX
    has started its CPU backend."""
    import numpyro

    numpyro.set_host_device_count(n)


def batch_mesh(devices=None):
    """A one-axis mesh named :data:`AXIS` over ``devices`` (default: the local ones)."""
    import jax
    import numpy as np
    from jax.sharding import Mesh

    devices = jax.local_devices() if devices is None else devices
    return Mesh(np.asarray(devices), (AXIS,))


__all__ = ["AXIS", "batch_mesh", "use_host_devices"]
