"""JAX's persistent compilation cache, switched on for the command line.

A fit compiles the likelihood, its gradient, the NUTS sampler and the
predictive draws: 25-30 s of XLA compilation on a 2-core CPU, more than the
sampling of a small campaign. Compiled programs depend only on the model and
the data's shapes, so a cache on disk lets the next ``granular-hammer`` process
(and repeated fits inside one process, which numpyro otherwise recompiles)
load them instead (``benchmarks/README.md`` has the measurement).

The command line enables it in ``$XDG_CACHE_HOME/granular-hammer/jax``
(``~/.cache/...`` by default); set ``GRANULAR_HAMMER_JAX_CACHE`` to another folder,
or to ``off`` to disable it. A cache folder that JAX was already given
(``JAX_COMPILATION_CACHE_DIR``) is left as it is. Library users call
:func:`enable_compilation_cache` themselves if they want it.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

ENV_VARIABLE = "GRANULAR_HAMMER_JAX_CACHE"
_OFF = {"off", "0", "no", "false", "none"}


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/granular-hammer/jax`` (``~/.cache`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "granular-hammer" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at ``path`` and cache every program.

    Without ``path``: ``GRANULAR_HAMMER_JAX_CACHE`` if set (``off`` disables the
    cache and returns None), else :func:`default_cache_dir`. If JAX already has a
    cache folder, that one is kept and returned. A folder that cannot be created
    only costs a warning: the run goes on, compiling as usual.
    """
    import jax

    configured = jax.config.jax_compilation_cache_dir
    if configured:
        return Path(configured)
    if path is None:
        value = os.environ.get(ENV_VARIABLE, "").strip()
        if value.lower() in _OFF:
            return None
        path = value or default_cache_dir()
    folder = Path(path).expanduser()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        warnings.warn(f"compilation cache disabled: cannot create {folder} ({err})",
                      RuntimeWarning, stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # The default skips programs that compile in under a second; the eager
    # operations of a fit are hundreds of those, and together cost seconds.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


__all__ = ["ENV_VARIABLE", "default_cache_dir", "enable_compilation_cache"]
