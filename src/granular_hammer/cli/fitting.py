"""The commands that fit: ``infer``, ``compare`` and ``holdout``."""

from __future__ import annotations

import time
from pathlib import Path

from granular_hammer import choices
from granular_hammer.cli.common import (
    POSTERIOR_READY,
    STARTED,
    chains_used,
    data_dir,
    draws_text,
    fail,
    fits_text,
    sampling_error,
    split_ids,
)
from granular_hammer.cli.common import settings as make_settings


def infer(args) -> int:
    from granular_hammer.data.schema import load_dataset

    if (error := sampling_error(args)) is not None:
        return fail(error)
    folder = data_dir(args.data_dir)
    dataset = load_dataset(folder)  # all checks before any computation
    from granular_hammer.inference.fit import infer
    from granular_hammer.viz.plots import pair_plot, posterior_predictive_plot

    # posterior.nc keeps the log-likelihood at the predictive's draws: only those computed
    settings = make_settings(args, lambda_mode=args.lambda_mode, solver=args.solver,
                             pointwise_draws="predictive")
    print(f"fitting {len(dataset.experiments)} experiments, {len(dataset.impacts)} depths: "
          f"{settings.chains} chains x ({settings.warmup} warm-up + "
          f"{draws_text(settings)} draws) "
          f"{chains_used(settings)}, "
          f"{'hierarchical' if settings.hierarchical else 'pooled'} model, {settings.law} law "
          f"in open beds, {settings.noise} "
          f"noise, solver {settings.solver}"
          f"{', weight included' if settings.include_weight else ''}"
          f"{', K_z population per law' if settings.friction_population == 'per-law' else ''}"
          ", float64")
    try:
        idata, table, diagnostics, problem = infer(dataset, settings)
    except ValueError as err:
        return fail(str(err))
    seconds = time.perf_counter() - STARTED
    for note in problem.notes:
        print(note)
    print(POSTERIOR_READY.format(seconds) + " (imports, data checks, compilation or the "
          "compilation cache, mode search, sampling, summary)")
    from granular_hammer.data import results

    # the notes (the parameterisation chosen, a second run after divergences) stay
    # with the verdict they explain
    out = results.write_fit(args.out, dataset, idata, table,
                            "\n".join((diagnostics.verdict(), *problem.notes)), folder)
    posterior_predictive_plot(idata, out / "posterior_predictive.png")
    pair_plot(idata, out / "pair.png")
    from granular_hammer.inference import sites

    shown = [n for n in sites.key_rows() if n in table.index]
    print(table.loc[shown, ["mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk",
                            "ess_tail"]].to_string(float_format=lambda x: f"{x:.4g}"))
    print(diagnostics.verdict())
    print(f"wrote {out / results.POSTERIOR}, {out / results.SUMMARY}, posterior_predictive.png, "
          f"pair.png, {results.DIAGNOSTICS}, {results.DATA}/")
    return 0


def compare(args) -> int:
    from granular_hammer.data.schema import load_dataset

    if (error := sampling_error(args)) is not None:
        return fail(error)
    given = args.laws if args.laws is not None else args.models
    flag = "--laws" if args.laws is not None else "--models"
    models = [m.strip() for m in given.split(",") if m.strip()]
    known = choices.MODELS + choices.OPEN_LAWS + ("janssen",)
    for model in models:
        name, at, population = model.partition("@")
        if name not in known:
            return fail(f"{flag}: unknown model or law {name!r} ({', '.join(known)})")
        if at and population not in choices.FRICTION_POPULATIONS:
            return fail(f"{flag}: unknown K_z population {population!r} in {model!r} "
                         "(@shared or @per-law)")
    if len(models) < 2 or len(set(models)) < len(models):
        return fail(f"{flag} needs two or more different candidates, e.g. unbounded,confined "
                     "or lateral,power,lateral+tip")
    if not 0.1 <= args.fraction <= 0.9:
        return fail("--fraction must be between 0.1 and 0.9")
    dataset = load_dataset(data_dir(args.data_dir))
    if {"confined", "janssen"} & set(models) and not (dataset.confinement() > 0).any():
        return fail("no experiment has a container diameter: the confined law cannot be "
                     "compared on these data")
    from granular_hammer.inference.compare import compare_models

    settings = make_settings(args)
    fits = 2 * len(models) if args.lfo else len(models)
    print(f"comparing {' vs '.join(models)} on {len(dataset.experiments)} experiments: "
          f"{fits} fits of {fits_text(settings)}")
    per, totals, _ = compare_models(dataset, settings, tuple(models), args.fraction, args.lfo)
    from granular_hammer.data import results
    from granular_hammer.viz.comparison import comparison_markdown

    out = results.write_comparison(args.out, per, totals,
                                   comparison_markdown(per, totals, args.fraction))
    print(totals.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    print(per.to_string(float_format=lambda x: f"{x:.2f}"))
    print(f"wrote {out / results.COMPARISON}, {results.COMPARISON_TOTALS}, "
          f"{results.COMPARISON_MARKDOWN}")
    return 0


def holdout(args) -> int:
    from granular_hammer.data.schema import load_dataset

    if (error := sampling_error(args)) is not None:
        return fail(error)
    dataset = load_dataset(data_dir(args.data_dir))
    only = split_ids(args.only)
    unknown = set(only or ()) - set(dataset.experiment_ids)
    if unknown:
        return fail(f"--only: no experiment {sorted(unknown)} in the data set")
    if len(dataset.experiment_ids) < 2:
        return fail("leave-one-out needs at least two experiments")
    from granular_hammer.analysis.holdout import LEAVE_NAMES, hold_out
    from granular_hammer.viz.analysis_plots import holdout_plot

    settings = make_settings(args)
    print(f"leave one {LEAVE_NAMES[args.leave]} out: "
          f"{len(only or dataset.experiment_ids)} series predicted, each fit of "
          f"{fits_text(settings)}", flush=True)
    per_blow, summary = hold_out(dataset, settings, only,
                                 say=lambda line: print(line, flush=True), leave=args.leave)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    per_blow.to_csv(out / "holdout.csv", index=False, float_format="%.6g")
    summary.to_csv(out / "holdout_summary.csv", index=False, float_format="%.6g")
    holdout_plot(per_blow, out / "holdout.png", args.leave)
    print(f"wrote {out / 'holdout.csv'}, holdout_summary.csv, holdout.png")
    return 0


__all__ = ["compare", "holdout", "infer"]
