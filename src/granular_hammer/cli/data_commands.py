"""The data commands: ``simulate``, ``validate``, ``report`` and ``dem`` (``validate``
and ``report`` on a data-set folder never import JAX)."""

from __future__ import annotations

from pathlib import Path

from granular_hammer.cli.common import data_dir, fail, split_ids
from granular_hammer.law_table import PARAMETERS, law_named
from granular_hammer.units import from_mm


def simulate(args) -> int:
    from granular_hammer.data.schema import load_experiments, write_dataset
    from granular_hammer.data.synthetic import simulate_dataset
    from granular_hammer.physics.parameters import ImpactorCannotStopError

    if args.impacts < 1:
        return fail("--impacts must be >= 1")
    if args.noise_mm < 0:
        return fail("--noise-mm must be >= 0")
    if args.kv <= 0 or args.kz <= 0 or (args.lambda_m is not None and args.lambda_m <= 0):
        return fail("--kv, --kz and --lambda-m must be > 0")
    values = {name: getattr(args, f"law_{name}") for name in PARAMETERS}
    for name, parameter in PARAMETERS.items():
        if not parameter.accepts(values[name]):  # |beta| > 10: N^beta leaves float64
            return fail(f"--{parameter.option} must be {parameter.bounds_text()} "
                        f"({parameter.description}), got {values[name]}")
    if args.solver == "closed_form" and not law_named(args.law).closed_form:
        return fail(f"the {args.law} law has no closed form: use --solver quadrature or "
                     "diffrax")
    experiments = load_experiments(args.experiments_csv)
    try:
        dataset = simulate_dataset(
            experiments, args.kv, args.kz, janssen_length=args.lambda_m,
            n_impacts=args.impacts, noise_m=from_mm(args.noise_mm), seed=args.seed,
            solver=args.solver, include_weight=args.weight, law=args.law,
            law_parameters=values)
    except (ImpactorCannotStopError, RuntimeError) as err:  # never stops, or a failed solve
        return fail(str(err))
    out = write_dataset(dataset, args.out)
    extra = "".join(f", {name} = {values[name]:g}" for name in law_named(args.law).parameter_names)
    law = (f"{args.law}{extra}" if args.lambda_m is None
           else f"confined (lambda = {args.lambda_m} m)")
    print(f"simulated {len(experiments)} experiments x {args.impacts} impacts, {law} law, "
          f"K_v = {args.kv}, K_z = {args.kz}, noise {args.noise_mm} mm -> {out}")
    return 0


def validate(args) -> int:
    from granular_hammer.data.schema import load_dataset, summarize_dataset

    folder = data_dir(args.data_dir)
    dataset = load_dataset(folder)
    print(summarize_dataset(dataset))
    return 0


def report(args) -> int:
    from granular_hammer.viz.report import resolve_inputs, write_report

    source = data_dir(args.source)
    inputs = resolve_inputs(source)  # validates the data before anything is written
    written = write_report(inputs, args.out)
    what = "data set and posterior" if inputs.posterior_dir is not None else "data set"
    print(f"report on the {what} in {source}: {len(inputs.dataset.experiments)} experiments")
    for note in inputs.notes:
        print(note)
    print("wrote " + ", ".join(str(p) for p in written.values()))
    return 0


def dem(args) -> int:
    from granular_hammer.dem.engine import DemUnavailable
    from granular_hammer.dem.spec import SpecError

    only = split_ids(args.only)
    if args.max_blows is not None and args.max_blows < 1:
        return fail("--max-blows must be >= 1")
    if args.threads < 1:
        return fail("--threads must be >= 1")
    from granular_hammer.dem.campaign import run_campaign, run_checks

    def say(line):
        print(line, flush=True)

    try:
        if args.checks:
            run_checks(args.spec, args.out, threads=args.threads, say=say)
            print(f"wrote {Path(args.out) / 'checks.json'}")
            return 0
        results = run_campaign(args.spec, args.out, only=only, threads=args.threads,
                               max_blows=args.max_blows, hours=args.hours, say=say)
    except (SpecError, DemUnavailable, ValueError) as err:
        return fail(str(err))
    for sid, state in results.items():
        print(f"{sid}: {state['blows_done']} blows, {state['status']}")
    print(f"wrote {Path(args.out) / 'experiments.csv'}, impacts.csv, provenance.json")
    return 0


__all__ = ["dem", "report", "simulate", "validate"]
