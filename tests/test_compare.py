"""Model comparison: leave-future-out scores against a hand computation; the CLI table."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import granular_hammer as gh
from granular_hammer.cli import main
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import write_dataset
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.compare import future_log_density, truncate

KV, KZ, RATIO = 6.0, 15.0, 0.25


def _data(n_impacts=20, seed=4):
    table = replica_experiments()
    exps = table[table["experiment_id"].isin(["fig2a_h200", "fig2c_steel", "fig4_dD40"])]
    exps = exps.reset_index(drop=True)
    lam = np.where(exps["experiment_id"] == "fig4_dD40", RATIO * exps["container_diameter_m"],
                   np.nan)
    return simulate_dataset(exps, KV, KZ, janssen_length=lam, n_impacts=n_impacts,
                            noise_m=3e-4, increment_scatter=0.05, seed=seed,
                            solver="closed_form")


def test_truncate_keeps_the_first_part_of_every_series():
    data = _data()
    past, cut = truncate(data, 0.5)
    assert cut == {"fig2a_h200": 10, "fig2c_steel": 10, "fig4_dD40": 10}
    assert past.impacts.groupby("experiment_id")["impact"].max().max() <= 10


def test_future_log_density_without_scatter_is_independent_gaussian_errors():
    data = _data()
    sigma = 3e-4
    lam = RATIO * 0.033 / 0.4
    kv = np.array([5.0, 6.5, 6.0])
    kz = np.array([14.0, 16.0, 15.0])
    posterior = xr.Dataset({
        "K_v_experiment": (("chain", "draw", "experiment"), kv[None, None]),
        "K_z_experiment": (("chain", "draw", "experiment"), kz[None, None]),
        "lambda_experiment_m": (("chain", "draw", "experiment"),
                                np.array([1.0, 1.0, lam])[None, None]),
        "sigma_m": (("chain", "draw"), np.array([[sigma]])),
    })
    cut = {"fig2a_h200": 12, "fig2c_steel": 8, "fig4_dD40": 15}
    scores = future_log_density(posterior, data, "auto", cut)
    batch = data.experiment_batch()
    for k, exp_id in enumerate(data.experiment_ids):
        e = gh.Experiment(*(float(np.asarray(getattr(batch, f))[k]) for f in (
            "impactor_diameter", "impactor_mass", "hammer_mass", "drop_height", "bulk_density",
            "container_diameter", "initial_depth")))
        model = np.asarray(gh.closed_form_series(e, gh.Prefactors(kv[k], kz[k], lam), 20,
                                                 law=exp_id == "fig4_dD40").depth)
        rows = data.impacts[(data.impacts.experiment_id == exp_id)
                            & (data.impacts.impact > cut[exp_id])]
        y, z = rows.depth_m.to_numpy(), model[rows.impact.to_numpy() - 1]
        expected = np.sum(-0.5 * ((y - z) / sigma) ** 2 - np.log(sigma)
                          - 0.5 * np.log(2 * np.pi))
        np.testing.assert_allclose(scores[exp_id], expected, rtol=1e-9)


def test_compare_cli_writes_loo_and_lfo_tables(tmp_path, capsys):
    data = write_dataset(_data(), tmp_path / "data")
    out = tmp_path / "cmp"
    assert main(["compare", str(data), "--out", str(out), "--chains", "1", "--warmup", "80",
                 "--draws", "80", "--no-hierarchical", "--target-accept", "0.85",
                 "--retry-target-accept", "none"]) == 0
    per = pd.read_csv(out / "comparison.csv", index_col=0)
    totals = pd.read_csv(out / "comparison_totals.csv")
    assert list(totals["model"]) == ["unbounded", "confined"]
    # the command's sampler settings reach every fit and refit (no retry asked for)
    assert totals["target_accept"].tolist() == totals["lfo_target_accept"].tolist() == [0.85] * 2
    for column in ("elpd_loo", "se", "p_loo", "elpd_lfo", "elpd_diff", "dse"):
        assert totals[column].notna().all(), column
    for column in ("loo_unbounded", "loo_confined", "lfo_unbounded", "lfo_confined",
                   "loo_diff_confined_minus_unbounded", "lfo_diff_confined_minus_unbounded"):
        assert per[column].notna().all(), column
    # the unbounded beds get the same law in both models; the narrow one does not
    assert abs(per.loc["fig2a_h200", "lfo_diff_confined_minus_unbounded"]) < 5.0
    assert per.loc["fig4_dD40", "lfo_diff_confined_minus_unbounded"] > 5.0
    assert "Model comparison" in (out / "comparison.md").read_text()
    assert "wrote" in capsys.readouterr().out


def test_compare_refuses_unknown_or_repeated_laws(tmp_path, capsys):
    for laws, message in (("lateral,cubic", "unknown model or law 'cubic'"),
                          ("lateral,lateral", "two or more different candidates"),
                          ("power", "two or more different candidates"),
                          ("lateral@shared,lateral@per-tube", "unknown K_z population"),
                          ("lateral@shared,lateral@shared", "two or more different")):
        assert main(["compare", "--laws", laws, "--out", str(tmp_path / "x")]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_candidates_are_models_or_laws():
    from granular_hammer.inference.compare import candidate_settings
    from granular_hammer.inference.fit import InferenceSettings

    base = InferenceSettings()
    assert candidate_settings("confined", base).model == "confined"
    assert candidate_settings("power", base).law == "power"
    assert candidate_settings("janssen", base).model == "confined"
    with pytest.raises(ValueError, match="unknown model or law"):
        candidate_settings("cubic", base)
    per_law = candidate_settings("lateral+hardening@per-law", base)
    assert (per_law.law, per_law.friction_population) == ("lateral+hardening", "per-law")
    assert candidate_settings("confined@shared", per_law).friction_population == "shared"
    assert candidate_settings("power", per_law).friction_population == "per-law"
    with pytest.raises(ValueError, match="K_z population"):
        candidate_settings("lateral@pooled", base)


def _totals(loo, dse, lfo):
    import pandas as pd

    frame = pd.DataFrame({"model": ["unbounded", "confined"], "elpd_loo": loo,
                          "elpd_lfo": lfo, "dse": dse})
    frame["loo_rank"] = frame["elpd_loo"].rank(ascending=False).astype(int) - 1
    return frame


def test_comparison_headline_separates_only_beyond_the_noise():
    """The headline names a preferred model only when the lead is beyond the noise
    (PSIS-LOO: twice the dse of the difference; leave-future-out: 1 nat); identical
    candidates (0 nats apart) are called a tie, not "preferred by 0.0 nats"."""
    import pandas as pd

    from granular_hammer.viz.comparison import comparison_markdown

    per = pd.DataFrame({"experiment": ["a"], "elpd": [0.0]}).set_index("experiment")
    clear = comparison_markdown(per, _totals([548.1, 629.6], [16.3, 0.0], [280.6, 320.1]), 0.5)
    assert "**Leave-future-out prefers `confined`** by 39.5 nats over `unbounded`" in clear
    assert "PSIS-LOO prefers `confined` by 81.5 +- 16.3 nats over `unbounded`" in clear
    tie = comparison_markdown(per, _totals([600.0, 600.0], [0.0, 0.0], [300.0, 300.0]), 0.5)
    assert "does not separate" in tie and "prefers" not in tie
    noisy = comparison_markdown(per, _totals([600.0, 610.0], [8.0, 0.0], [300.0, 305.0]), 0.5)
    assert "PSIS-LOO does not separate `confined` and `unbounded` (10.0 +- 8.0 nats:" in noisy
    assert "Leave-future-out prefers `confined`** by 5.0 nats" in noisy


def test_comparison_names_the_fits_not_to_trust():
    """A candidate whose fit or leave-future-out refit did not converge, or whose
    future density is -inf, is named under the headline with what went wrong (on the
    DEM data the power law's fit had R-hat 1.59 and the tip law's refit 1000
    divergences and -inf, and the headline gave their numbers as they were)."""
    import pandas as pd

    from granular_hammer.viz.comparison import comparison_markdown

    per = pd.DataFrame({"experiment": ["a"], "elpd": [0.0]}).set_index("experiment")
    totals = _totals([700.0, 740.0], [6.0, 0.0], [-np.inf, 380.0])
    totals["max_r_hat"] = [1.004, 1.59]
    totals["divergences"] = [0, 202]
    totals["lfo_max_r_hat"] = [np.nan, 1.003]
    totals["lfo_divergences"] = [1000, 0]
    page = comparison_markdown(per, totals, 0.5)
    assert "**Fits not to trust**" in page
    assert "- `confined`: its fit has max R-hat 1.59 and 202 divergences" in page
    assert ("- `unbounded`: its leave-future-out refit has max R-hat nan and 1000 divergences; "
            "its leave-future-out density is -inf") in page
    clean = _totals([700.0, 740.0], [6.0, 0.0], [350.0, 380.0])
    clean["max_r_hat"], clean["divergences"] = [1.004, 1.006], [0, 0]
    assert "not to trust" not in comparison_markdown(per, clean, 0.5)
    # the importance path: R-hat is NaN by construction and says nothing; its own
    # checks (k-hat, ESS) decide
    weighed = _totals([700.0, 740.0], [6.0, 0.0], [350.0, 380.0])
    weighed["path"], weighed["ok"], weighed["pareto_k_importance"] = (
        ["importance", "importance"], [True, False], [0.41, 0.83])
    weighed["max_r_hat"], weighed["divergences"] = [np.nan, np.nan], [0, 0]
    page = comparison_markdown(per, weighed, 0.5)
    assert "`unbounded`" not in page.split("**Fits not to trust**")[1]
    assert ("- `confined`: its fit has importance weights that fail their checks (Pareto "
            "k-hat 0.83)") in page


def test_every_fitting_command_takes_the_default_path():
    """compare and holdout fit on the default path with its convergence rule (draws
    until converged, importance sampling where it holds), not a fixed 500 + 500 of NUTS
    (issue 38.4: a compare of three laws took 12 min 50 s)."""
    from granular_hammer.cli.parser import build_parser
    from granular_hammer.inference.fit import InferenceSettings

    default = InferenceSettings()
    parser = build_parser()
    for argv in (["compare", "--out", "x"], ["holdout", "--out", "x"],
                 ["infer", "--out", "x"]):
        args = parser.parse_args(argv)
        assert (args.chains, args.warmup, args.draws, args.sampler, args.max_draws) == (
            default.chains, default.warmup, default.draws, default.sampler,
            default.max_draws), argv

