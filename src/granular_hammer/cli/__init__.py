"""Command line: ``granular-hammer simulate|validate|infer|report|compare|plan|design|holdout|dem``.

It parses (:mod:`~granular_hammer.cli.parser`), calls the package and prints; the
commands live by what they do (:mod:`~granular_hammer.cli.data_commands`,
:mod:`~granular_hammer.cli.fitting`, :mod:`~granular_hammer.cli.planning`), the choices
and defaults they offer in :mod:`granular_hammer.choices`, and file layouts in
:mod:`granular_hammer.data.results`. Every command that computes with JAX uses its
persistent compilation cache (:mod:`granular_hammer.compile_cache`;
``GRANULAR_HAMMER_JAX_CACHE=off`` disables it); ``validate`` and ``report`` on a
data-set folder do not import JAX at all.
"""

from __future__ import annotations

import warnings  # noqa: E402

from granular_hammer.cli.common import (  # first: it notes the command's start
    POSTERIOR_READY,
    configure_logging,
    fail,
    set_up_devices,
    show_warnings,
)
from granular_hammer.cli.parser import build_parser  # noqa: E402
from granular_hammer.compile_cache import enable_compilation_cache  # noqa: E402
from granular_hammer.data.results import ResultsError  # noqa: E402
from granular_hammer.data.schema import DataError, DataWarning  # noqa: E402


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(quiet=getattr(args, "quiet", False), verbose=getattr(args, "verbose", False))
    set_up_devices(args)
    if args.command not in ("validate", "report", "dem"):
        enable_compilation_cache()  # before anything compiles; GRANULAR_HAMMER_JAX_CACHE=off
        from granular_hammer.precision import enable_float64

        enable_float64()  # before any array is made: every JAX command computes in float64
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        try:
            code = args.func(args)
        except DataError as err:
            code = fail(str(err))
        except (FileNotFoundError, ResultsError) as err:
            code = fail(str(err))
        except FloatingPointError as err:  # sampling.SamplerStartError: nothing to sample
            code = fail(f"numerical failure: {err}", 3)
    # Replayed only once the recorder is gone: inside the block every replayed warning
    # would be recorded again, appended to the list being read (an endless loop).
    show_warnings(caught)
    return code


def run() -> int:
    """The console script ``granular-hammer``: :func:`main`, then an exit without the
    interpreter's last garbage collection over every object the command made (JAX's
    traces and caches): ``gc.freeze`` leaves them to be freed by reference count alone.
    That collection took 1.4 s of a warm ``infer`` (0.35 s frozen, 0.1 s with
    ``os._exit``, which would skip more than a collection). Only for a process that
    ends here; a caller of :func:`main` keeps its collector."""
    import gc
    import sys

    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    gc.freeze()
    return code


__all__ = ["POSTERIOR_READY", "build_parser", "main", "run"]

