"""Command line: ``granular-hammer simulate|validate|infer|report|compare|plan|holdout|dem``.

It parses, calls the package and prints; file layouts belong to
:mod:`granular_hammer.data.results`. Every command that computes with JAX uses its
persistent compilation cache (:mod:`granular_hammer.compile_cache`;
``GRANULAR_HAMMER_JAX_CACHE=off`` disables it); ``validate`` and ``report`` on a
data-set folder do not import JAX at all.
"""

from __future__ import annotations

import time

_STARTED = time.perf_counter()  # before anything heavy is imported: the command's start

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

from granular_hammer.compile_cache import enable_compilation_cache  # noqa: E402
from granular_hammer.data.results import ResultsError  # noqa: E402
from granular_hammer.data.schema import DataError, DataWarning, write_json  # noqa: E402
from granular_hammer.units import from_mm, to_mm  # noqa: E402

POSTERIOR_READY = "posterior in {:.1f} s from the command's start"
"""What ``infer`` prints once the posterior is summarised (benchmarks/regimes.py reads it)."""
LAW_CHOICES = ("lateral", "lateral+tip", "power", "lateral+hardening", "power+hardening")
"""Friction laws of open beds (``granular_hammer.physics.laws.LAWS`` less the Janssen-like
law, which ``--model`` places; a test keeps the two lists equal without importing JAX
here)."""
MODEL_CHOICES = ("unbounded", "confined", "auto")
HOLDOUT_LEAVE = ("setup", "series", "diameter")  # analysis.holdout.LEAVE, without JAX
TARGET_ACCEPT, RETRY_TARGET_ACCEPT = 0.9, 0.95
"""Defaults of ``--target-accept`` and ``--retry-target-accept``: those of
``inference.fit.InferenceSettings``, without JAX (a test keeps them equal)."""
MAX_HARDENING = 10.0
"""The largest |beta| that ``simulate --hardening`` accepts (the prior's sd is 1)."""


def _fail(message: str, code: int = 2) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def _cmd_simulate(args) -> int:
    from granular_hammer.data.schema import load_experiments, write_dataset
    from granular_hammer.data.synthetic import simulate_dataset
    from granular_hammer.physics.parameters import ImpactorCannotStopError

    if args.impacts < 1:
        return _fail("--impacts must be >= 1")
    if args.noise_mm < 0:
        return _fail("--noise-mm must be >= 0")
    if args.kv <= 0 or args.kz <= 0 or (args.lambda_m is not None and args.lambda_m <= 0):
        return _fail("--kv, --kz and --lambda-m must be > 0")
    if args.kp < 0 or args.exponent <= 0:
        return _fail("--kp must be >= 0 and --exponent > 0")
    if not (math.isfinite(args.hardening) and abs(args.hardening) <= MAX_HARDENING):
        # beyond that, N^beta over a few hundred blows leaves float64's range
        return _fail(f"--hardening must be a number from -{MAX_HARDENING} to {MAX_HARDENING}")
    from granular_hammer.physics.laws import LAWS, law_index

    if args.solver == "closed_form" and not LAWS[law_index(args.law)].closed_form:
        return _fail(f"the {args.law} law has no closed form: use --solver quadrature or "
                     "diffrax")
    experiments = load_experiments(args.experiments_csv)
    try:
        dataset = simulate_dataset(
            experiments, args.kv, args.kz, janssen_length=args.lambda_m,
            n_impacts=args.impacts, noise_m=from_mm(args.noise_mm), seed=args.seed,
            solver=args.solver, include_weight=args.weight, law=args.law, tip=args.kp,
            exponent=args.exponent, hardening=args.hardening)
    except (ImpactorCannotStopError, RuntimeError) as err:  # never stops, or a failed solve
        return _fail(str(err))
    out = write_dataset(dataset, args.out)
    extra = {"lateral": "", "lateral+tip": f", K_p = {args.kp}",
             "power": f", n = {args.exponent}",
             "lateral+hardening": f", beta = {args.hardening}",
             "power+hardening": f", n = {args.exponent}, beta = {args.hardening}"}[args.law]
    law = (f"{args.law}{extra}" if args.lambda_m is None
           else f"confined (lambda = {args.lambda_m} m)")
    print(f"simulated {len(experiments)} experiments x {args.impacts} impacts, {law} law, "
          f"K_v = {args.kv}, K_z = {args.kz}, noise {args.noise_mm} mm -> {out}")
    return 0


def _cmd_validate(args) -> int:
    from granular_hammer.data.schema import load_dataset, summarize_dataset

    data_dir = _data_dir(args.data_dir)
    dataset = load_dataset(data_dir)
    print(summarize_dataset(dataset))
    return 0


def _cmd_infer(args) -> int:
    from granular_hammer.data.schema import load_dataset

    if min(args.chains, args.warmup, 1 if args.draws == "auto" else args.draws,
           args.max_draws) < 1:
        return _fail("--chains, --warmup, --draws and --max-draws must be >= 1")
    data_dir = _data_dir(args.data_dir)
    dataset = load_dataset(data_dir)  # all checks before any computation
    from granular_hammer.inference.fit import infer
    from granular_hammer.viz.plots import pair_plot, posterior_predictive_plot

    settings = _settings(args, lambda_mode=args.lambda_mode, solver=args.solver,
                         max_draws=args.max_draws)
    print(f"fitting {len(dataset.experiments)} experiments, {len(dataset.impacts)} depths: "
          f"{settings.chains} chains x ({settings.warmup} warm-up + "
          f"{_draws_text(settings)} draws) "
          f"{_chains_used(settings)}, "
          f"{'hierarchical' if settings.hierarchical else 'pooled'} model, {settings.law} law "
          f"in open beds, {settings.noise} "
          f"noise, solver {settings.solver}"
          f"{', weight included' if settings.include_weight else ''}"
          f"{', K_z population per law' if settings.friction_population == 'per-law' else ''}"
          ", float64")
    try:
        idata, table, diagnostics, problem = infer(dataset, settings)
    except ValueError as err:
        return _fail(str(err))
    seconds = time.perf_counter() - _STARTED
    for note in problem.notes:
        print(note)
    print(POSTERIOR_READY.format(seconds) + " (imports, data checks, compilation or the "
          "compilation cache, mode search, sampling, summary)")
    from granular_hammer.data import results

    # the notes (the parameterisation chosen, a second run after divergences) stay
    # with the verdict they explain
    out = results.write_fit(args.out, dataset, idata, table,
                            "\n".join((diagnostics.verdict(), *problem.notes)), data_dir)
    posterior_predictive_plot(idata, out / "posterior_predictive.png")
    pair_plot(idata, out / "pair.png")
    from granular_hammer.inference import sites

    shown = [n for n in sites.KEY_ROWS if n in table.index]
    print(table.loc[shown, ["mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk",
                            "ess_tail"]].to_string(float_format=lambda x: f"{x:.4g}"))
    print(diagnostics.verdict())
    print(f"wrote {out / results.POSTERIOR}, {out / results.SUMMARY}, posterior_predictive.png, "
          f"pair.png, {results.DIAGNOSTICS}, {results.DATA}/")
    return 0


def _draw_count(value: str):
    """``--draws``: a positive number, or ``auto``."""
    if value == "auto":
        return value
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of draws or auto, got {value!r}"
                                         ) from None


def _draws_text(settings) -> str:
    from granular_hammer.inference.fit import R_HAT_TARGET

    if settings.draws == "auto":
        return (f"auto (until R-hat <= {R_HAT_TARGET} and ESS >= {settings.ess_target}, at most "
                f"{settings.max_draws})")
    return str(settings.draws)


KZ_POPULATIONS = ("shared", "per-law")  # model.FRICTION_POPULATIONS, without importing JAX
KZ_POPULATION_HELP = ("shared (default, the paper's premise): one population K_z for "
                      "every experiment; per-law: the experiments under the Janssen-like law "
                      "scatter around their own population K_z_janssen (their K_z multiplies "
                      "lambda^2 exp(z/lambda), the open beds' z^2), with the same spread")


def _settings(args, **more):
    """The sampler settings of a sampling command (``--chains`` ... ``--weight``)."""
    from granular_hammer.inference.fit import InferenceSettings

    common = dict(chains=args.chains, warmup=args.warmup, draws=args.draws, seed=args.seed,
                  hierarchical=getattr(args, "hierarchical", True), noise=args.noise,
                  hierarchy=getattr(args, "hierarchy", "auto"),
                  chain_method=args.chain_method, include_weight=args.weight,
                  friction_population=getattr(args, "kz_population", "shared"),
                  target_accept=args.target_accept, retry_target_accept=args.retry_target_accept)
    for name in ("model", "law"):
        if getattr(args, name, None) is not None and name not in more:
            common[name] = getattr(args, name)
    return InferenceSettings(**common, **more)


def _acceptance(value: str) -> float:
    """``--target-accept``: a number strictly between 0 and 1."""
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1, got {value!r}"
                                         ) from None
    if not 0.0 < number < 1.0:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1, got {value!r}")
    return number


def _retry_acceptance(value: str):
    """``--retry-target-accept``: as ``--target-accept``, or ``none``."""
    return None if value == "none" else _acceptance(value)


def _add_acceptance_arguments(parser) -> None:
    """``--target-accept`` and ``--retry-target-accept`` of a sampling command."""
    parser.add_argument("--target-accept", type=_acceptance, default=TARGET_ACCEPT,
                        help="NUTS's target acceptance probability (the step size's "
                             f"adaptation; default {TARGET_ACCEPT:g})")
    parser.add_argument("--retry-target-accept", type=_retry_acceptance,
                        default=RETRY_TARGET_ACCEPT,
                        help="a fit with divergences is sampled once more, from the same "
                             "start, at this target (smaller steps) and keeps those draws "
                             f"(default {RETRY_TARGET_ACCEPT:g}; none: never)")


def _chains_used(settings) -> str:
    """E.g. "parallel on 4 cpu device(s)": the chain method a fit will really use."""
    import jax

    from granular_hammer.inference.fit import effective_chain_method

    return (f"{effective_chain_method(settings)} on {jax.local_device_count()} "
            f"{jax.default_backend()} device(s)")


def _cmd_report(args) -> int:
    from granular_hammer.viz.report import resolve_inputs, write_report

    source = _data_dir(args.source)
    inputs = resolve_inputs(source)  # validates the data before anything is written
    written = write_report(inputs, args.out)
    what = "data set and posterior" if inputs.posterior_dir is not None else "data set"
    print(f"report on the {what} in {source}: {len(inputs.dataset.experiments)} experiments")
    for note in inputs.notes:
        print(note)
    print("wrote " + ", ".join(str(p) for p in written.values()))
    return 0


def _cmd_compare(args) -> int:
    from granular_hammer.data.schema import load_dataset

    given = args.laws if args.laws is not None else args.models
    flag = "--laws" if args.laws is not None else "--models"
    models = [m.strip() for m in given.split(",") if m.strip()]
    known = MODEL_CHOICES + LAW_CHOICES + ("janssen",)
    for model in models:
        name, at, population = model.partition("@")
        if name not in known:
            return _fail(f"{flag}: unknown model or law {name!r} ({', '.join(known)})")
        if at and population not in KZ_POPULATIONS:
            return _fail(f"{flag}: unknown K_z population {population!r} in {model!r} "
                         "(@shared or @per-law)")
    if len(models) < 2 or len(set(models)) < len(models):
        return _fail(f"{flag} needs two or more different candidates, e.g. unbounded,confined "
                     "or lateral,power,lateral+tip")
    if not 0.1 <= args.fraction <= 0.9:
        return _fail("--fraction must be between 0.1 and 0.9")
    dataset = load_dataset(_data_dir(args.data_dir))
    if {"confined", "janssen"} & set(models) and not (dataset.confinement() > 0).any():
        return _fail("no experiment has a container diameter: the confined law cannot be "
                     "compared on these data")
    from granular_hammer.inference.compare import compare_models

    settings = _settings(args)
    fits = 2 * len(models) if args.lfo else len(models)
    print(f"comparing {' vs '.join(models)} on {len(dataset.experiments)} experiments: "
          f"{fits} fits of {settings.chains} x ({settings.warmup} + {settings.draws}) "
          f"{_chains_used(settings)}")
    per, totals, _ = compare_models(dataset, settings, tuple(models), args.fraction, args.lfo)
    from granular_hammer.data import results
    from granular_hammer.viz.report import comparison_markdown

    out = results.write_comparison(args.out, per, totals,
                                   comparison_markdown(per, totals, args.fraction))
    print(totals.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    print(per.to_string(float_format=lambda x: f"{x:.2f}"))
    print(f"wrote {out / results.COMPARISON}, {results.COMPARISON_TOTALS}, "
          f"{results.COMPARISON_MARKDOWN}")
    return 0


def _cmd_plan(args) -> int:
    import math

    import numpy as np

    values = {"--impactor-diameter-m": args.impactor_diameter_m,
              "--impactor-mass-kg": args.impactor_mass_kg,
              "--hammer-mass-kg": args.hammer_mass_kg,
              "--bulk-density-kg-m3": args.bulk_density_kg_m3,
              "--target-depth-m": args.target_depth_m}
    if args.impacts is None:
        values["--drop-height-m"] = args.drop_height_m
    for name, value in values.items():
        if value is None or not value > 0 or not math.isfinite(value):
            return _fail(f"{name} must be given and > 0")
    if args.initial_depth_m < 0:
        return _fail("--initial-depth-m must be >= 0")
    if args.target_depth_m <= args.initial_depth_m:
        return _fail(f"--target-depth-m ({args.target_depth_m}) must be deeper than "
                     f"--initial-depth-m ({args.initial_depth_m})")
    if args.container_diameter_m is not None and (
            args.container_diameter_m <= args.impactor_diameter_m):
        return _fail("--container-diameter-m must be larger than --impactor-diameter-m")
    if args.impacts is not None and args.impacts < 1:
        return _fail("--impacts must be >= 1")
    from granular_hammer.data import results

    results.posterior_file(args.posterior_dir)  # a clear error before any work
    from granular_hammer.analysis.plan import (
        Setup,
        drop_height_for,
        impacts_to_reach,
        interval,
        plan_plot,
        posterior_worlds,
    )

    setup = Setup(args.impactor_diameter_m, args.impactor_mass_kg, args.hammer_mass_kg,
                  args.drop_height_m or 0.0, args.bulk_density_kg_m3,
                  args.container_diameter_m or math.inf, args.initial_depth_m)
    posterior = results.read_posterior(args.posterior_dir).posterior
    try:
        worlds = posterior_worlds(posterior, setup, args.draws, args.seed, law=args.law)
    except ValueError as err:
        return _fail(str(err))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    target_mm = to_mm(args.target_depth_m)
    if args.impacts is None:
        answer = impacts_to_reach(setup, worlds, args.target_depth_m, args.max_impacts,
                                  args.seed)
        question = (f"blows to reach {target_mm:.1f} mm from {to_mm(args.initial_depth_m):.1f} "
                    f"mm with h = {100 * args.drop_height_m:.1f} cm")
        quantity, unit, scale = "impacts", "", 1.0
        figure = plan_plot(answer, out / "plan.png", "blows needed", question)
    else:
        answer = drop_height_for(setup, worlds, args.target_depth_m, args.impacts,
                                 seed=args.seed)
        question = f"drop height to reach {target_mm:.1f} mm in {args.impacts} blows"
        quantity, unit, scale = "drop_height_m", " cm", 100.0
        figure = plan_plot(answer * 100.0, out / "plan.png", "drop height h [cm]", question)
    mid, lo, hi = interval(answer)
    beyond = float(np.mean(~np.isfinite(answer)))
    result = {"question": question, "quantity": quantity, "median": mid, "hdi_3%": lo,
              "hdi_97%": hi, "fraction_beyond_range": beyond, "draws": worlds.n,
              "confined_law": worlds.confined,
              "law": "janssen" if worlds.confined else worlds.open_law, "setup": setup.__dict__}
    write_json(out / "plan.json", result)  # strict JSON: an unbounded D is null
    np.savetxt(out / "plan_draws.csv", answer, header=quantity, comments="", fmt="%.8g")

    def show(x):
        return "beyond range" if not np.isfinite(x) else f"{scale * x:.4g}{unit}"

    law = "confined (Janssen-like)" if worlds.confined else worlds.open_law
    print(f"{question} ({law} law, {worlds.n} posterior draws):")
    print(f"  median {show(mid)}, 94% interval [{show(lo)}, {show(hi)}]"
          + (f"; {100 * beyond:.0f}% of draws beyond the search range" if beyond else ""))
    print(f"wrote {out / 'plan.json'}, {out / 'plan_draws.csv'}, {figure}")
    return 0


def _cmd_design(args) -> int:
    import time

    from granular_hammer.data import results

    results.posterior_file(args.posterior_dir)  # a clear error before any work
    if args.draws < 2:
        return _fail("--draws must be >= 2")
    from granular_hammer.analysis import design
    from granular_hammer.data.schema import load_dataset

    if args.candidates is not None:
        candidates = design.load_candidates(args.candidates)
        source = args.candidates
    else:
        fitted = load_dataset(results.data_dir(args.posterior_dir))
        posterior = results.read_posterior(args.posterior_dir).posterior
        candidates = design.default_candidates(
            fitted, args.impacts, confined=sites_lambda(posterior))
        source = f"default grid around the fitted set-ups ({len(candidates)} candidates)"
    posterior = results.read_posterior(args.posterior_dir).posterior
    start = time.perf_counter()
    try:
        ranked = design.expected_information(posterior, candidates, args.target, args.draws,
                                             args.seed)
    except ValueError as err:
        return _fail(str(err))
    seconds = time.perf_counter() - start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ranked.to_csv(out / "design.csv", index=False, float_format="%.6g")
    figure = design.design_plot(ranked, out / "design.png")
    line = design.recommendation(ranked, args.target)
    (out / "design.txt").write_text(line + "\n")
    print(f"{len(ranked)} candidates ({source}) ranked by the expected information about "
          f"{args.target} of one more series, {ranked.attrs['draws']} posterior draws, "
          f"{seconds:.1f} s")
    print(ranked.head(5)[["experiment_id", "eig_nats", "sd_after_K_v_over_K_z"]].to_string(
        index=False, float_format=lambda x: f"{x:.4g}"))
    print(line)
    print(f"wrote {out / 'design.csv'}, {figure.name}, design.txt")
    return 0


def sites_lambda(posterior) -> bool:
    """Whether a posterior can plan confined candidates (it has lambda/D)."""
    from granular_hammer.inference import sites

    return sites.LAMBDA_OVER_D in posterior


def _cmd_holdout(args) -> int:
    from granular_hammer.data.schema import load_dataset

    dataset = load_dataset(_data_dir(args.data_dir))
    only = [s.strip() for s in args.only.split(",")] if args.only else None
    unknown = set(only or ()) - set(dataset.experiment_ids)
    if unknown:
        return _fail(f"--only: no experiment {sorted(unknown)} in the data set")
    if len(dataset.experiment_ids) < 2:
        return _fail("leave-one-out needs at least two experiments")
    from granular_hammer.analysis.holdout import LEAVE_NAMES, hold_out, holdout_plot

    settings = _settings(args)
    print(f"leave one {LEAVE_NAMES[args.leave]} out: "
          f"{len(only or dataset.experiment_ids)} series predicted, each fit of "
          f"{settings.chains} x ({settings.warmup} + {settings.draws}) "
          f"{_chains_used(settings)}", flush=True)
    per_blow, summary = hold_out(dataset, settings, only,
                                 say=lambda line: print(line, flush=True), leave=args.leave)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    per_blow.to_csv(out / "holdout.csv", index=False, float_format="%.6g")
    summary.to_csv(out / "holdout_summary.csv", index=False, float_format="%.6g")
    holdout_plot(per_blow, out / "holdout.png", args.leave)
    print(f"wrote {out / 'holdout.csv'}, holdout_summary.csv, holdout.png")
    return 0


def _cmd_dem(args) -> int:
    from granular_hammer.dem.engine import DemUnavailable
    from granular_hammer.dem.spec import SpecError

    only = [s.strip() for s in args.only.split(",")] if args.only else None
    if args.max_blows is not None and args.max_blows < 1:
        return _fail("--max-blows must be >= 1")
    if args.threads < 1:
        return _fail("--threads must be >= 1")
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
        return _fail(str(err))
    for sid, state in results.items():
        print(f"{sid}: {state['blows_done']} blows, {state['status']}")
    print(f"wrote {Path(args.out) / 'experiments.csv'}, impacts.csv, provenance.json")
    return 0


def _data_dir(given) -> Path:
    if given is not None:
        return Path(given)
    from granular_hammer.data.shipped import shipped_data_dir

    path = shipped_data_dir()
    print(f"no DATA_DIR given: using the shipped synthetic replica data set {path}")
    return path


def _set_up_devices(args) -> None:
    """Every sampling command (it has ``--chains`` and ``--chain-method``): one host
    CPU device per chain for parallel chains. Must run before JAX starts its CPU
    backend, so before any command does any work."""
    if getattr(args, "chain_method", None) == "parallel" and getattr(args, "chains", 1) > 1:
        from granular_hammer.devices import use_host_devices

        use_host_devices(args.chains)


def _show_warnings(caught) -> None:
    """Print each recorded warning once: a DataWarning as ``warning: ...``, any other
    in its usual form (subject to the filters now in force)."""
    for w in caught:
        if issubclass(w.category, DataWarning):
            print(f"warning: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granular-hammer",
        description="Penetration of a cylinder into sand by successive impacts: simulate, "
                    "validate, infer and report.",
        epilog="Compiled programs are cached in $XDG_CACHE_HOME/granular-hammer/jax "
               "(~/.cache/...): later runs on data of the same shape skip most of the "
               "compilation. GRANULAR_HAMMER_JAX_CACHE=DIR moves the cache, "
               "GRANULAR_HAMMER_JAX_CACHE=off disables it.")
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="simulate a data set from an experiment table")
    sim.add_argument("experiments_csv", help="experiments.csv (or a data-set folder)")
    sim.add_argument("--kv", type=float, required=True, help="inertial prefactor K_v")
    sim.add_argument("--kz", type=float, required=True, help="friction prefactor K_z")
    sim.add_argument("--lambda-m", type=float, default=None,
                     help="Janssen length lambda [m]: use the confined law everywhere")
    sim.add_argument("--law", choices=LAW_CHOICES, default="lateral",
                     help="friction law (without --lambda-m): lateral K_z rho g d z^2, "
                          "lateral+tip adds K_p rho g d^2 z, power K_z rho g d^(3-n) z^n, "
                          "lateral+hardening multiplies blow N's friction by N^beta, "
                          "power+hardening both")
    sim.add_argument("--kp", type=float, default=0.0, help="tip prefactor K_p (lateral+tip)")
    sim.add_argument("--exponent", type=float, default=2.0, help="exponent n (power)")
    sim.add_argument("--hardening", type=float, default=0.0,
                     help="history exponent beta (lateral+hardening)")
    sim.add_argument("--impacts", type=int, default=125, help="blows per experiment")
    sim.add_argument("--noise-mm", type=float, default=0.0,
                     help="sd of the depth measurement error [mm]; 0 = the model exactly")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--solver", choices=["diffrax", "closed_form", "quadrature"],
                     default="diffrax", help="one-impact solver (same model)")
    sim.add_argument("--method", dest="solver", choices=["diffrax", "closed_form", "quadrature"],
                     help=argparse.SUPPRESS)  # the old name of --solver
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
    inf.add_argument("--model", choices=MODEL_CHOICES, default="auto",
                     help="where the Janssen-like law applies; auto: where d/D >= 0.3")
    inf.add_argument("--law", choices=LAW_CHOICES, default="lateral",
                     help="friction law elsewhere: lateral (the paper's z^2), lateral+tip "
                          "(infers K_p), power (infers n; no closed form: solved by quadrature), "
                          "lateral+hardening (infers beta: blow N meets N^beta times the "
                          "friction), power+hardening (infers n and beta; quadrature)")
    inf.add_argument("--chains", type=int, default=4)
    inf.add_argument("--warmup", type=int, default=150,  # fit.InferenceSettings.warmup
                     help="warm-up iterations per chain (from the Laplace start)")
    inf.add_argument("--draws", type=_draw_count, default="auto",
                     help="draws per chain, or auto (the default): until every variable the "
                          "verdict judges (population level, each experiment's K_v and K_z) "
                          "has R-hat <= 1.01 and bulk and tail ESS >= 400 (at most "
                          "--max-draws per chain); --warmup 1000 --draws 1000 is the old "
                          "fixed length")
    inf.add_argument("--max-draws", type=int, default=5000,
                     help="with --draws auto: the most draws per chain")
    inf.add_argument("--seed", type=int, default=0)
    inf.add_argument("--no-hierarchical", dest="hierarchical", action="store_false",
                     help="pool all experiments (one K_v, one K_z)")
    inf.add_argument("--hierarchy", choices=["auto", "data-centred", "classic"],
                     default="auto",
                     help="parameterisation of the hierarchy (the same model): data-centred "
                          "(no funnel when the preparations agree, as on clean data), classic "
                          "(K_z centred; efficient when they differ); auto chooses from "
                          "no-pooling fits of each series and says which")
    inf.add_argument("--lambda", dest="lambda_mode", choices=["janssen", "free"],
                     default="janssen",
                     help="janssen: lambda = (lambda/D) D with one inferred ratio; free: one "
                          "lambda per container")
    inf.add_argument("--solver", choices=["auto", "closed_form", "quadrature", "diffrax"],
                     default="auto",
                     help="one-impact solver inside the likelihood (same model); auto: the "
                          "closed form where the law has one, else the same solution in "
                          "integral form by quadrature; diffrax: the ODE integrator")
    inf.add_argument("--noise", choices=["process", "measurement"], default="process",
                     help="process (default): impact-to-impact scatter plus photo error (Kalman "
                          "filter); it contains the measurement-only model at scatter 0, so "
                          "the data decide how much scatter there is. measurement: "
                          "independent photo error only")
    _add_acceptance_arguments(inf)
    inf.add_argument("--chain-method", choices=["vectorized", "parallel", "sequential"],
                     default="parallel",
                     help="parallel (default): one CPU device per chain, run on threads "
                          "(2x faster than vectorized for 4 chains on 2 cores); vectorized: "
                          "all chains in one program, in lockstep")
    inf.add_argument("--weight", action="store_true",
                     help="include the weight m g of impactor and hammer (off in the paper's "
                          "model); plan uses what the fit used")
    inf.add_argument("--kz-population", choices=KZ_POPULATIONS, default="shared",
                     help=KZ_POPULATION_HELP)
    inf.set_defaults(func=_cmd_infer)

    rep = sub.add_parser("report", help="the paper's analysis: master curve, z_c and N_c "
                                        "scaling, alpha vs d/D, figures and a report page")
    rep.add_argument("source", nargs="?", default=None,
                     help="a data-set folder, or an `infer` output folder (adds the posterior); "
                          "default: the shipped synthetic replica")
    rep.add_argument("--out", required=True, help="output folder")
    rep.set_defaults(func=_cmd_report)

    cmp_ = sub.add_parser("compare", help="unbounded vs confined friction: PSIS-LOO and "
                                           "leave-future-out, per experiment and overall")
    cmp_.add_argument("data_dir", nargs="?", default=None)
    cmp_.add_argument("--out", required=True)
    cmp_.add_argument("--models", default="unbounded,confined",
                      help="candidates, comma separated: where the Janssen-like law applies "
                           "(unbounded, confined, auto) or friction laws (lateral, "
                           "lateral+tip, power, janssen)")
    cmp_.add_argument("--laws", default=None,
                      help="friction laws to rank, e.g. lateral,power,lateral+tip (with "
                           "--model's placement of the Janssen-like law); replaces --models. "
                           "A candidate ending in @shared or @per-law sets its K_z "
                           "population (--kz-population), e.g. "
                           "lateral+hardening@shared,lateral+hardening@per-law")
    cmp_.add_argument("--model", choices=MODEL_CHOICES, default="auto",
                      help="with --laws: where the Janssen-like law applies")
    cmp_.add_argument("--chains", type=int, default=2)
    cmp_.add_argument("--warmup", type=int, default=500)
    cmp_.add_argument("--draws", type=int, default=500)
    cmp_.add_argument("--seed", type=int, default=0)
    cmp_.add_argument("--fraction", type=float, default=0.5,
                      help="leave-future-out: fit the first FRACTION of each series")
    cmp_.add_argument("--no-lfo", dest="lfo", action="store_false",
                      help="PSIS-LOO only (half the fits)")
    cmp_.add_argument("--no-hierarchical", dest="hierarchical", action="store_false")
    cmp_.add_argument("--noise", choices=["process", "measurement"], default="process")
    _add_acceptance_arguments(cmp_)
    cmp_.add_argument("--chain-method", choices=["vectorized", "parallel", "sequential"],
                      default="parallel", help="as for infer")
    cmp_.add_argument("--weight", action="store_true",
                     help="include the weight m g of impactor and hammer (off in the paper's "
                          "model); plan uses what the fit used")
    cmp_.add_argument("--kz-population", choices=KZ_POPULATIONS, default="shared",
                     help=KZ_POPULATION_HELP)
    cmp_.set_defaults(func=_cmd_compare)

    plan = sub.add_parser(
        "plan", help="from a posterior: blows needed to reach a depth, or the drop height "
                     "that reaches it in N blows, with credible intervals")
    plan.add_argument("posterior_dir", help="an `infer` output folder (posterior.nc)")
    plan.add_argument("--target-depth-m", type=float, required=True, help="depth to reach [m]")
    plan.add_argument("--impactor-diameter-m", type=float, required=True)
    plan.add_argument("--impactor-mass-kg", type=float, required=True)
    plan.add_argument("--hammer-mass-kg", type=float, required=True)
    plan.add_argument("--bulk-density-kg-m3", type=float, required=True)
    plan.add_argument("--drop-height-m", type=float, default=None,
                      help="drop height [m] (asks: how many blows?)")
    plan.add_argument("--impacts", type=int, default=None,
                      help="number of blows (asks: which drop height?)")
    plan.add_argument("--container-diameter-m", type=float, default=None,
                      help="D [m]; omit for an unbounded bed")
    plan.add_argument("--initial-depth-m", type=float, default=0.05)
    plan.add_argument("--max-impacts", type=int, default=2000,
                      help="search range for the number of blows")
    plan.add_argument("--draws", type=int, default=1000, help="posterior draws to use")
    plan.add_argument("--seed", type=int, default=0)
    plan.add_argument("--law", choices=LAW_CHOICES, default=None,
                      help="friction law of an open bed (default: the one the fit used)")
    plan.add_argument("--out", required=True, help="output folder")
    plan.set_defaults(func=_cmd_plan)
    des = sub.add_parser(
        "design", help="which experiment next: rank candidate set-ups by the expected "
                       "information gain of one more series (Fisher information of the "
                       "model from the posterior)")
    des.add_argument("posterior_dir", help="an `infer` output folder (posterior.nc)")
    des.add_argument("--out", required=True)
    des.add_argument("--candidates", default=None,
                     help="CSV of set-ups: the experiments.csv columns plus `impacts` "
                          "(default: a grid of drop height x impactor diameter x container "
                          "around the fitted set-ups)")
    des.add_argument("--target", default="K_v,K_z",
                     choices=["K_v,K_z", "K_v/K_z", "K_v", "K_z", "lambda/D", "K_z_janssen"])
    des.add_argument("--impacts", type=int, default=None,
                     help="blows per candidate of the default grid (default: the campaign's "
                          "median)")
    des.add_argument("--draws", type=int, default=16, help="posterior draws to average over")
    des.add_argument("--seed", type=int, default=0)
    des.set_defaults(func=_cmd_design)
    hold = sub.add_parser(
        "holdout", help="leave one set-up out: fit the others, predict its whole series "
                        "(a new bed preparation from the hierarchy) and count the blows "
                        "inside the 94%% predictive band")
    hold.add_argument("data_dir", nargs="?", default=None)
    hold.add_argument("--out", required=True)
    hold.add_argument("--only", default=None, help="comma-separated experiment ids to hold out")
    hold.add_argument("--leave", choices=HOLDOUT_LEAVE, default="setup",
                      help="setup (default): leave out every series of the held-out set-up "
                           "(same impactor, hammer, drop, container and z0; its other bed "
                           "preparations too); series: only the held-out series; "
                           "diameter: every series with its impactor diameter (a new "
                           "impactor)")
    hold.add_argument("--model", choices=MODEL_CHOICES, default="auto")
    hold.add_argument("--law", choices=LAW_CHOICES, default="lateral")
    hold.add_argument("--noise", choices=["process", "measurement"], default="process")
    _add_acceptance_arguments(hold)
    hold.add_argument("--chains", type=int, default=4)
    hold.add_argument("--warmup", type=int, default=500)
    hold.add_argument("--draws", type=int, default=500)
    hold.add_argument("--seed", type=int, default=0)
    hold.add_argument("--chain-method", choices=["vectorized", "parallel", "sequential"],
                      default="parallel")
    hold.add_argument("--weight", action="store_true",
                     help="include the weight m g of impactor and hammer (off in the paper's "
                          "model); plan uses what the fit used")
    hold.add_argument("--kz-population", choices=KZ_POPULATIONS, default="shared",
                     help=KZ_POPULATION_HELP)
    hold.set_defaults(func=_cmd_holdout)

    dem = sub.add_parser(
        "dem", help="virtual experiments: run a DEM campaign spec (LAMMPS, the dem extra) "
                    "and write it as a data set; resumes where it stopped")
    dem.add_argument("spec", help="campaign spec (TOML), e.g. data/dem/spec.toml")
    dem.add_argument("--out", required=True, help="output folder (data set, state, restarts)")
    dem.add_argument("--only", default=None, help="comma-separated series ids to run")
    dem.add_argument("--max-blows", type=int, default=None,
                     help="stop each series after this many more blows")
    dem.add_argument("--hours", type=float, default=None,
                     help="stop starting new blows after this many hours")
    dem.add_argument("--threads", type=int, default=1, help="OpenMP threads for LAMMPS")
    dem.add_argument("--checks", action="store_true",
                     help="instead of the series: the grains' angle of repose and a steel "
                          "ball dropped from three heights, against Uehara's law "
                          "(checks.json)")
    dem.set_defaults(func=_cmd_dem)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _set_up_devices(args)
    if args.command not in ("validate", "report", "dem"):
        enable_compilation_cache()  # before anything compiles; GRANULAR_HAMMER_JAX_CACHE=off
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        try:
            code = args.func(args)
        except DataError as err:
            code = _fail(str(err))
        except (FileNotFoundError, ResultsError) as err:
            code = _fail(str(err))
        except FloatingPointError as err:  # sampling.SamplerStartError: nothing to sample
            code = _fail(f"numerical failure: {err}", 3)
    # Replayed only once the recorder is gone: inside the block every replayed warning
    # would be recorded again, appended to the list being read (an endless loop).
    _show_warnings(caught)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
