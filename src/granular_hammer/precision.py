"""Float64: one explicit switch, made by the entry points that compute.

The package computes in float64: its closed-form oracles are checked to 1e-9 m, and
NUTS needs gradients that float32 does not deliver. JAX's default is float32, and
the precision is a process-wide setting (``jax_enable_x64``), so it is switched on
by :func:`enable_float64`, never by importing a module. The command line calls it
before any JAX command does work, and so do the library's entry points that fit or
simulate (``infer``, ``simulate_dataset``, ``compare_models``, ``hold_out``, the plan's
and the design's posterior draws, the report's simulation). The physics functions
(``impact_series``, the closed forms, the diffrax integrator) refuse to run in
float32 (:class:`Float64Required`) rather than return float32 results silently:

>>> import granular_hammer as gh
>>> gh.enable_float64()   # before creating arrays

``jax.config.update("jax_enable_x64", True)`` or ``numpyro.enable_x64()`` do the same.
Call it before creating JAX arrays: an array made in float32 stays float32.
"""

from __future__ import annotations

import jax


class Float64Required(RuntimeError):
    """A computation of the package was asked for while JAX computes in float32."""


def enable_float64() -> None:
    """Switch JAX to float64 for this process (``jax_enable_x64``)."""
    jax.config.update("jax_enable_x64", True)


def float64_enabled() -> bool:
    """Whether JAX computes in float64 now."""
    return bool(jax.config.jax_enable_x64)


def require_float64(what: str) -> None:
    """Raise :class:`Float64Required`, naming ``what``, unless float64 is on."""
    if not float64_enabled():
        raise Float64Required(
            f"{what} computes in float64, and JAX is in float32: call "
            "granular_hammer.enable_float64() (or jax.config.update('jax_enable_x64', True)) "
            "first, before creating arrays")


__all__ = ["Float64Required", "enable_float64", "float64_enabled", "require_float64"]
