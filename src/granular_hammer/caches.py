"""One registry of the package's caches of compiled programs, and one ``clear_caches``.

The package keeps compiled programs so that a second fit of data of the same shape
compiles nothing: the one-blow solvers, the likelihoods, the bound models, the
compiled potentials and samplers, the predictive maps. Each such cache is made with
:func:`cached` (a ``functools.lru_cache`` that registers itself) or registered with
:func:`register`, and :func:`clear_caches` empties them all, together with JAX's own
caches if asked: a benchmark that times a cold start, or a long session that has
fitted many shapes and wants the memory back.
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


__all__ = ["cached", "clear_caches", "register", "registered"]
