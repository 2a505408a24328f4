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


def _cmd_infer(args) -> int:
    import os

    import numpyro

    from granular_hammer.data import load_dataset

    if min(args.chains, args.warmup, args.draws) < 1:
        return _fail("--chains, --warmup and --draws must be >= 1")
    data_dir = _data_dir(args.data_dir)
    dataset = load_dataset(data_dir)  # all checks before any computation
    if args.chain_method == "parallel":
        numpyro.set_host_device_count(min(args.chains, os.cpu_count() or 1))
    from granular_hammer.inference import InferenceSettings, infer
    from granular_hammer.plots import pair_plot, posterior_predictive_plot

    settings = InferenceSettings(
        chains=args.chains, warmup=args.warmup, draws=args.draws, seed=args.seed,
        model=args.model, hierarchical=args.hierarchical, lambda_mode=args.lambda_mode,
        method=args.solver, target_accept=args.target_accept, chain_method=args.chain_method,
        noise=args.noise)
    print(f"fitting {len(dataset.experiments)} experiments, {len(dataset.impacts)} depths: "
          f"{settings.chains} chains x ({settings.warmup} warm-up + {settings.draws} draws), "
          f"{'hierarchical' if settings.hierarchical else 'pooled'} model, {settings.noise} "
          f"noise, solver "
          f"{settings.method}, float64")
    try:
        idata, table, diagnostics, problem = infer(dataset, settings)
    except ValueError as err:
        return _fail(str(err))
    for note in problem.notes:
        print(note)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from granular_hammer.data import write_dataset

    write_dataset(dataset, out / "data")  # `report OUT_DIR` reads the data from here
    if (data_dir / "truth.json").exists():  # simulated data keep their label and truths
        import shutil

        shutil.copy(data_dir / "truth.json", out / "data" / "truth.json")
    idata.to_netcdf(str(out / "posterior.nc"))
    table.to_csv(out / "summary.csv", index_label="parameter")
    posterior_predictive_plot(idata, out / "posterior_predictive.png")
    pair_plot(idata, out / "pair.png")
    (out / "diagnostics.txt").write_text(diagnostics.verdict() + "\n")
    shown = [n for n in ("K_v", "K_z", "K_v/K_z", "A", "B", "lambda/D", "sigma_m")
             if n in table.index]
    print(table.loc[shown, ["mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk",
                            "ess_tail"]].to_string(float_format=lambda x: f"{x:.4g}"))
    print(diagnostics.verdict())
    print(f"wrote {out / 'posterior.nc'}, {out / 'summary.csv'}, posterior_predictive.png, "
          "pair.png, diagnostics.txt, data/")
    return 0


def _cmd_report(args) -> int:
    from granular_hammer.report import resolve_inputs, write_report

    source = _data_dir(args.source)
    inputs = resolve_inputs(source)  # validates the data before anything is written
    written = write_report(inputs, args.out)
    what = "data set and posterior" if inputs.posterior_dir is not None else "data set"
    print(f"report on the {what} in {source}: {len(inputs.dataset.experiments)} experiments")
    for note in inputs.notes:
        print(note)
    print("wrote " + ", ".join(str(p) for p in written.values()))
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
    inf = sub.add_parser("infer", help="posterior of K_v, K_z (and lambda) from a data set")
    inf.add_argument("data_dir", nargs="?", default=None,
                     help="data-set folder (default: the shipped synthetic replica)")
    inf.add_argument("--out", required=True, help="output folder")
    inf.add_argument("--model", choices=["unbounded", "confined", "auto"], default="auto",
                     help="friction law; auto: confined where d/D >= 0.3")
    inf.add_argument("--chains", type=int, default=4)
    inf.add_argument("--warmup", type=int, default=1000)
    inf.add_argument("--draws", type=int, default=1000)
    inf.add_argument("--seed", type=int, default=0)
    inf.add_argument("--no-hierarchical", dest="hierarchical", action="store_false",
                     help="pool all experiments (one K_v, one K_z)")
    inf.add_argument("--lambda", dest="lambda_mode", choices=["janssen", "free"],
                     default="janssen",
                     help="janssen: lambda = (lambda/D) D with one inferred ratio; free: one "
                          "lambda per container")
    inf.add_argument("--solver", choices=["closed_form", "diffrax"], default="closed_form",
                     help="one-impact solver inside the likelihood (same model)")
    inf.add_argument("--noise", choices=["process", "measurement"], default="process",
                     help="process: impact-to-impact scatter plus photo error (Kalman filter); "
                          "measurement: independent photo error only")
    inf.add_argument("--target-accept", type=float, default=0.9)
    inf.add_argument("--chain-method", choices=["vectorized", "parallel", "sequential"],
                     default="vectorized")
    inf.set_defaults(func=_cmd_infer)

    rep = sub.add_parser("report", help="the paper's analysis: master curve, z_c and N_c "
                                        "scaling, alpha vs d/D, figures and a report page")
    rep.add_argument("source", nargs="?", default=None,
                     help="a data-set folder, or an `infer` output folder (adds the posterior); "
                          "default: the shipped synthetic replica")
    rep.add_argument("--out", required=True, help="output folder")
    rep.set_defaults(func=_cmd_report)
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
