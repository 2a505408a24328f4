"""Command line: ``granular-hammer simulate|validate|infer|report``."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from granular_hammer.data import DataError, DataWarning


def _fail(message: str, code: int = 2) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def _cmd_simulate(args) -> int:
    from granular_hammer.data import load_experiments, write_dataset
    from granular_hammer.model import SolverOptions
    from granular_hammer.params import ImpactorCannotStopError
    from granular_hammer.simulate import simulate_dataset

    if args.impacts < 1:
        return _fail("--impacts must be >= 1")
    if args.noise_mm < 0:
        return _fail("--noise-mm must be >= 0")
    if args.kv <= 0 or args.kz <= 0 or (args.lambda_m is not None and args.lambda_m <= 0):
        return _fail("--kv, --kz and --lambda-m must be > 0")
    experiments = load_experiments(args.experiments_csv)
    try:
        dataset = simulate_dataset(
            experiments, args.kv, args.kz, janssen_length=args.lambda_m,
            n_impacts=args.impacts, noise_m=args.noise_mm * 1e-3, seed=args.seed,
            method=args.method, options=SolverOptions(include_weight=args.weight))
    except ImpactorCannotStopError as err:
        return _fail(str(err))
    out = write_dataset(dataset, args.out)
    law = "unbounded" if args.lambda_m is None else f"confined (lambda = {args.lambda_m} m)"
    print(f"simulated {len(experiments)} experiments x {args.impacts} impacts, {law} law, "
          f"K_v = {args.kv}, K_z = {args.kz}, noise {args.noise_mm} mm -> {out}")
    return 0


def _cmd_validate(args) -> int:
    from granular_hammer.data import load_dataset, summarize_dataset

    data_dir = _data_dir(args.data_dir)
    dataset = load_dataset(data_dir)
    print(summarize_dataset(dataset))
    return 0


def _data_dir(given) -> Path:
    if given is not None:
        return Path(given)
    from granular_hammer.paths import shipped_data_dir

    path = shipped_data_dir()
    print(f"no DATA_DIR given: using the shipped synthetic replica data set {path}")
    return path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granular-hammer",
        description="Penetration of a cylinder into sand by successive impacts: simulate, "
                    "validate, infer and report.")
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="simulate a data set from an experiment table")
    sim.add_argument("experiments_csv", help="experiments.csv (or a data-set folder)")
    sim.add_argument("--kv", type=float, required=True, help="inertial prefactor K_v")
    sim.add_argument("--kz", type=float, required=True, help="friction prefactor K_z")
    sim.add_argument("--lambda-m", type=float, default=None,
                     help="Janssen length lambda [m]: use the confined law everywhere")
    sim.add_argument("--impacts", type=int, default=125, help="blows per experiment")
    sim.add_argument("--noise-mm", type=float, default=0.0,
                     help="sd of the depth measurement error [mm]; 0 = the model exactly")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--method", choices=["diffrax", "closed_form"], default="diffrax")
    sim.add_argument("--weight", action="store_true",
                     help="include the weight m g (off in the paper's model)")
    sim.add_argument("--out", required=True, help="output data-set folder")
    sim.set_defaults(func=_cmd_simulate)

    val = sub.add_parser("validate", help="check a data set and summarise it")
    val.add_argument("data_dir", nargs="?", default=None)
    val.set_defaults(func=_cmd_validate)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        try:
            code = args.func(args)
        except DataError as err:
            code = _fail(str(err))
        except FileNotFoundError as err:
            code = _fail(str(err))
        finally:
            for w in caught:
                if issubclass(w.category, DataWarning):
                    print(f"warning: {w.message}", file=sys.stderr)
                else:
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
