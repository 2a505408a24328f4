"""One registry of the package's caches of compiled programs, and one ``clear_caches``.

The package keeps compiled programs so that a second fit of data of the same shape
compiles nothing: the one-blow solvers, the likelihoods, the bound models, the
compiled potentials and samplers, the predictive maps. Each such cache is made with
:func:`cached` (a ``functools.lru_cache`` that registers itself) or registered with
:func:`register`, and :func:`clear_caches` empties them all, together with JAX's own
caches if asked: a benchmark that times a cold start, or a long session that has
fitted many shapes and wants the memory back.

:func:`relieve_memory_maps`, which every fit calls first, empties them (JAX's too) when
the process holds more than :data:`MAP_SHARE` of the memory maps the kernel allows it
(``vm.max_map_count``): every compiled CPU program lives in maps of its own (about 15
for a small one), and a session that keeps thousands of them alive reaches the limit,
where XLA's compiler aborts the process instead of raising
(``benchmarks/memory_maps.py`` reproduces it; the docs' design notes).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

_CLEARERS: list[Callable[[], None]] = []


def register(clear: Callable[[], None]) -> Callable[[], None]:
    """Register a function that empties a cache; returns it."""
    _CLEARERS.append(clear)
    return clear


def cached(maxsize: int):
    """``functools.lru_cache(maxsize)``, registered for :func:`clear_caches`."""
    def decorate(function):
        wrapped = functools.lru_cache(maxsize=maxsize)(function)
        register(wrapped.cache_clear)
        return wrapped

    return decorate


def registered() -> int:
    """How many caches are registered (modules register theirs when imported)."""
    return len(_CLEARERS)


def clear_caches(jax_caches: bool = False) -> None:
    """Empty every registered cache; with ``jax_caches``, JAX's too
    (``jax.clear_caches``: its tracing and compilation caches)."""
    for clear in _CLEARERS:
        clear()
    if jax_caches:
        import jax

        jax.clear_caches()


MAP_SHARE = 0.5
"""The share of ``vm.max_map_count`` beyond which :func:`relieve_memory_maps` clears."""


def memory_maps() -> tuple[int, int] | None:
    """``(maps held, maps allowed)`` of this process; None where the system does not
    say (not Linux)."""
    try:
        with open("/proc/self/maps", "rb") as f:
            held = sum(1 for _ in f)
        with open("/proc/sys/vm/max_map_count") as f:
            allowed = int(f.read())
    except (OSError, ValueError):
        return None
    return held, allowed


def relieve_memory_maps(share: float = MAP_SHARE) -> bool:
    """Empty every cache, JAX's included, when this process holds more than ``share``
    of the memory maps it may: before XLA runs out of them (and aborts the process)
    in a long session of many fits. Returns whether it cleared (and logs it)."""
    counts = memory_maps()
    if counts is None or counts[0] <= share * counts[1]:
        return False
    import gc
    import logging

    clear_caches(jax_caches=True)
    gc.collect()
    after = memory_maps()
    logging.getLogger("granular_hammer").info(
        "compiled programs held %d of the %d memory maps allowed: caches cleared (%s now); "
        "the next fit compiles again", counts[0], counts[1],
        "?" if after is None else after[0])
    return True


__all__ = ["MAP_SHARE", "cached", "clear_caches", "memory_maps", "register", "registered",
           "relieve_memory_maps"]
