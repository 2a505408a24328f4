"""What the commands share: the command's start, errors, the data folder, sampler
settings from the parsed options, and the replay of recorded warnings."""

from __future__ import annotations

import time

STARTED = time.perf_counter()  # before anything heavy is imported: the command's start

import logging  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from granular_hammer.data.schema import DataWarning  # noqa: E402

POSTERIOR_READY = "posterior in {:.1f} s from the command's start"
"""What ``infer`` prints once the posterior is summarised (benchmarks/regimes.py reads it)."""


def configure_logging(quiet: bool = False, verbose: bool = False) -> None:
    """The package's messages (logger ``granular_hammer``: the sampler's progress, the
    rounds of ``draws="auto"``) on stderr, one plain line each: INFO and above by
    default, WARNING and above with ``--quiet``, DEBUG too with ``--verbose``."""
    logger = logging.getLogger("granular_hammer")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    logger.handlers[:] = [handler]
    logger.propagate = False
    logger.setLevel(logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO)


def fail(message: str, code: int = 2) -> int:
    """Print ``error: message`` to stderr and return the exit code."""
    print(f"error: {message}", file=sys.stderr)
    return code


def data_dir(given) -> Path:
    """The data folder a command was given, or the shipped replica (said so)."""
    if given is not None:
        return Path(given)
    from granular_hammer.data.shipped import shipped_data_dir

    path = shipped_data_dir()
    print(f"no DATA_DIR given: using the shipped synthetic replica data set {path}")
    return path


def sampling_error(args) -> str | None:
    """What is wrong with a sampling command's counts (``--chains``, ``--warmup``,
    ``--draws``, ``--max-draws``), or None."""
    if min(args.chains, args.warmup, 1 if args.draws == "auto" else args.draws,
           args.max_draws) < 1:
        return "--chains, --warmup, --draws and --max-draws must be >= 1"
    return None


def settings(args, **more):
    """The sampler settings of a sampling command (its sampling options, see
    :func:`granular_hammer.cli.parser.add_sampling_options`)."""
    from granular_hammer.inference.fit import InferenceSettings

    common = dict(chains=args.chains, warmup=args.warmup, draws=args.draws, seed=args.seed,
                  hierarchical=getattr(args, "hierarchical", True), noise=args.noise,
                  hierarchy=getattr(args, "hierarchy", "auto"),
                  chain_method=args.chain_method, include_weight=args.weight,
                  friction_population=getattr(args, "kz_population", "shared"),
                  target_accept=args.target_accept, retry_target_accept=args.retry_target_accept,
                  sampler=args.sampler, max_draws=args.max_draws)
    for name in ("model", "law"):
        if getattr(args, name, None) is not None and name not in more:
            common[name] = getattr(args, name)
    return InferenceSettings(**common, **more)


def fits_text(settings) -> str:
    """E.g. "4 x (150 + auto (...)) parallel on 4 cpu device(s), sampler auto": how each
    fit of a command samples."""
    return (f"{settings.chains} x ({settings.warmup} + {draws_text(settings)}) "
            f"{chains_used(settings)}, sampler {settings.sampler}")


def draws_text(settings) -> str:
    from granular_hammer.inference.settings import R_HAT_TARGET

    if settings.draws == "auto":
        return (f"auto (until R-hat <= {R_HAT_TARGET} and ESS >= {settings.ess_target}, at most "
                f"{settings.max_draws})")
    return str(settings.draws)


def chains_used(settings) -> str:
    """E.g. "parallel on 4 cpu device(s)": the chain method a fit will really use."""
    import jax

    from granular_hammer.inference.settings import effective_chain_method

    return (f"{effective_chain_method(settings)} on {jax.local_device_count()} "
            f"{jax.default_backend()} device(s)")


def set_up_devices(args) -> None:
    """Every sampling command (it has ``--chains`` and ``--chain-method``): one host
    CPU device per chain for parallel chains. Must run before JAX starts its CPU
    backend, so before any command does any work."""
    if getattr(args, "chain_method", None) == "parallel" and getattr(args, "chains", 1) > 1:
        from granular_hammer.devices import use_host_devices

        use_host_devices(args.chains)


def show_warnings(caught) -> None:
    """Print each recorded warning once: a DataWarning as ``warning: ...``, any other
    in its usual form (subject to the filters now in force)."""
    for w in caught:
        if issubclass(w.category, DataWarning):
            print(f"warning: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def split_ids(given: str | None) -> list[str] | None:
    """A comma-separated ``--only`` list, or None."""
    return [s.strip() for s in given.split(",")] if given else None


__all__ = ["POSTERIOR_READY", "STARTED", "chains_used", "configure_logging", "data_dir",
           "draws_text", "fail", "fits_text", "sampling_error", "set_up_devices", "settings",
           "show_warnings", "split_ids"]
