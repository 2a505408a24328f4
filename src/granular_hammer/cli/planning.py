"""The commands that ask a posterior a question: ``plan`` and ``design``."""

from __future__ import annotations

import math
import time
from pathlib import Path

from granular_hammer.cli.common import fail
from granular_hammer.data.schema import write_json
from granular_hammer.units import to_mm


def plan(args) -> int:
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
            return fail(f"{name} must be given and > 0")
    if args.initial_depth_m < 0:
        return fail("--initial-depth-m must be >= 0")
    if args.target_depth_m <= args.initial_depth_m:
        return fail(f"--target-depth-m ({args.target_depth_m}) must be deeper than "
                     f"--initial-depth-m ({args.initial_depth_m})")
    if args.container_diameter_m is not None and (
            args.container_diameter_m <= args.impactor_diameter_m):
        return fail("--container-diameter-m must be larger than --impactor-diameter-m")
    if args.impacts is not None and args.impacts < 1:
        return fail("--impacts must be >= 1")
    from granular_hammer.data import results

    results.posterior_file(args.posterior_dir)  # a clear error before any work
    from granular_hammer.analysis.plan import (
        Setup,
        drop_height_for,
        impacts_to_reach,
        interval,
        posterior_worlds,
    )
    from granular_hammer.viz.analysis_plots import plan_plot

    setup = Setup(args.impactor_diameter_m, args.impactor_mass_kg, args.hammer_mass_kg,
                  args.drop_height_m or 0.0, args.bulk_density_kg_m3,
                  args.container_diameter_m or math.inf, args.initial_depth_m)
    posterior = results.read_posterior(args.posterior_dir).posterior
    try:
        worlds = posterior_worlds(posterior, setup, args.draws, args.seed, law=args.law)
    except ValueError as err:
        return fail(str(err))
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


def design(args) -> int:
    from granular_hammer.data import results

    results.posterior_file(args.posterior_dir)  # a clear error before any work
    if args.draws < 2:
        return fail("--draws must be >= 2")
    from granular_hammer.analysis import design
    from granular_hammer.data.schema import load_dataset
    from granular_hammer.inference import sites

    if args.candidates is not None:
        candidates = design.load_candidates(args.candidates)
        source = args.candidates
    else:
        fitted = load_dataset(results.data_dir(args.posterior_dir))
        posterior = results.read_posterior(args.posterior_dir).posterior
        candidates = design.default_candidates(
            fitted, args.impacts, confined=sites.LAMBDA_OVER_D in posterior)
        source = f"default grid around the fitted set-ups ({len(candidates)} candidates)"
    posterior = results.read_posterior(args.posterior_dir).posterior
    start = time.perf_counter()
    try:
        ranked = design.expected_information(posterior, candidates, args.target, args.draws,
                                             args.seed)
    except ValueError as err:
        return fail(str(err))
    seconds = time.perf_counter() - start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ranked.to_csv(out / "design.csv", index=False, float_format="%.6g")
    from granular_hammer.viz.analysis_plots import design_plot

    figure = design_plot(ranked, out / "design.png")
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


__all__ = ["design", "plan"]
