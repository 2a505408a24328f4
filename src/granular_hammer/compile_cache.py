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

JAX's cache keeps compiled programs, not traced ones: a warm run still traced and
lowered every program (the model, its gradient, the filter inside: about 6 s of a
17 s confined fit). :func:`stored_jit` keeps that step too, with ``jax.export``: the
lowered program is serialised next to the compilation cache (``...-programs``) under
a key of everything it was traced from (the function's identity, the arguments'
tree and shapes, the package's source, the versions of JAX and the libraries traced
into it), and a later process loads it instead of tracing.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import warnings
from pathlib import Path

log = logging.getLogger(__name__)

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

    global _PROGRAMS
    configured = jax.config.jax_compilation_cache_dir
    if configured:
        _PROGRAMS = _programs_folder(Path(configured))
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
    _PROGRAMS = _programs_folder(folder)
    return folder


_PROGRAMS: Path | None = None
"""Where :func:`stored_jit` keeps lowered programs (None: nowhere, plain ``jax.jit``)."""


PROGRAMS_VARIABLE = "GRANULAR_HAMMER_STORED_PROGRAMS"
"""Set to ``off`` to keep the compilation cache but trace every program (what a warm
run cost before :func:`stored_jit`; ``benchmarks/regimes.py --command`` compares)."""


def _programs_folder(folder: Path) -> Path | None:
    if os.environ.get(PROGRAMS_VARIABLE, "").strip().lower() in _OFF:
        return None
    return folder.with_name(folder.name + "-programs")


@functools.cache
def _environment() -> str:
    """What a lowered program depends on besides its function and arguments: this
    package's source (every module, hashed) and the versions of what it traces."""
    from importlib import metadata

    import jax

    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.relative_to(Path(__file__).parent).as_posix().encode())
        digest.update(path.read_bytes())
    for name in ("jax", "jaxlib", "numpyro", "diffrax", "equinox", "lineax", "optimistix",
                 "numpy"):
        try:
            digest.update(f"{name}={metadata.version(name)}".encode())
        except metadata.PackageNotFoundError:
            digest.update(f"{name}=none".encode())
    digest.update(f"x64={jax.config.jax_enable_x64} {jax.default_backend()} "
                  f"{jax.device_count()}".encode())
    return digest.hexdigest()


def identity(obj) -> str | None:
    """A description of ``obj`` that is the same in every process (a function's module
    and name; a ``functools.partial``'s, with its arguments' reprs), or None where
    there is none (a repr with a memory address, a lambda, a closure)."""
    if isinstance(obj, functools.partial):
        parts = [identity(obj.func)] + [repr(a) for a in obj.args] + [
            f"{k}={v!r}" for k, v in sorted(obj.keywords.items())]
    elif callable(obj) and hasattr(obj, "__qualname__"):
        if "<" in obj.__qualname__:  # a lambda or a local function: nothing stable
            return None
        parts = [f"{obj.__module__}.{obj.__qualname__}"]
    else:
        parts = [repr(obj)]
    if any(p is None or " at 0x" in p for p in parts):
        return None
    return "|".join(parts)


class stored_jit:  # noqa: N801 (used like jax.jit)
    """``jax.jit(fn)`` whose lowered program is kept on disk (see the module docstring).

    ``name`` and ``origin`` say what ``fn`` is: ``origin`` must determine everything
    ``fn`` closes over (e.g. the model's :func:`identity`); with ``origin`` None, or
    while no cache is enabled, this is plain ``jax.jit``. Arguments are pytrees of
    arrays (every leaf traced). A program that cannot be exported (a host callback)
    or a stored one that does not load is traced as usual, and said at DEBUG level.
    ``mesh``: the devices a program that spans several (``shard_map``) runs on (its
    shape is part of the key).
    """

    def __init__(self, fn, name: str, origin: str | None, mesh=None):
        import jax

        self._fn, self._name, self._origin, self._mesh = fn, name, origin, mesh
        self._jit = jax.jit(fn)
        self._calls: dict = {}
        functools.update_wrapper(self, fn)

    def __call__(self, *args):
        import jax
        import numpy as np

        folder = _PROGRAMS
        if folder is None or self._origin is None:
            return self._jit(*args)
        leaves, tree = jax.tree.flatten(args)
        avals = tuple((tuple(np.shape(x)), np.dtype(x.dtype if hasattr(x, "dtype") else
                                                     np.result_type(x)).str) for x in leaves)
        call = self._calls.get((tree, avals))
        if call is None:
            call = self._calls[(tree, avals)] = self._program(folder, leaves, tree, avals)
        return call(*leaves)

    def _program(self, folder: Path, leaves, tree, avals):
        import jax
        from jax import export

        mesh = "" if self._mesh is None else repr(dict(self._mesh.shape))
        key = hashlib.sha256("\n".join(
            [self._name, self._origin, mesh, str(tree), repr(avals), _environment()]).encode()
        ).hexdigest()[:32]
        path = folder / f"{self._name}-{key}.jaxexport"
        exported = None
        if path.exists():
            try:
                exported = export.deserialize(bytearray(path.read_bytes()))
            except Exception as err:  # noqa: BLE001 (a stale or broken file: trace again)
                log.debug(f"{path.name}: not loaded ({err}); tracing")
        if exported is None:
            def flat(*xs):
                return self._fn(*jax.tree.unflatten(tree, xs))

            specs = [jax.ShapeDtypeStruct(shape, dtype) for shape, dtype in avals]
            try:
                # over a mesh: the arguments replicated on it (the program splits
                # them itself), so that the stored program spans the mesh's devices
                place = ({} if self._mesh is None else
                         {"in_shardings": jax.sharding.NamedSharding(
                             self._mesh, jax.sharding.PartitionSpec())})
                exported = export.export(jax.jit(flat, **place))(*specs)
                folder.mkdir(parents=True, exist_ok=True)
                partial = path.with_suffix(f".{os.getpid()}.part")
                partial.write_bytes(exported.serialize())
                partial.replace(path)  # atomic: a reader never sees half a file
            except Exception as err:  # noqa: BLE001 (not exportable: plain jit)
                log.debug(f"{self._name}: not stored ({err})")
                if exported is None:
                    return lambda *xs: self._jit(*jax.tree.unflatten(tree, xs))
        if self._mesh is None:
            return jax.jit(exported.call)
        return jax.jit(exported.call, in_shardings=exported.in_shardings_jax(self._mesh))


__all__ = ["ENV_VARIABLE", "PROGRAMS_VARIABLE", "default_cache_dir", "enable_compilation_cache",
           "identity", "stored_jit"]
