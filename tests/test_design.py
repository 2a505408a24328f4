"""Experimental design: the Fisher-information ranking against refits of simulated
series (the realised shrinkage), the command line, and bad candidate tables."""

import numpy as np
import pandas as pd
import pytest

from granular_hammer.analysis import design
from granular_hammer.cli import main
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import write_dataset
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer

SETTINGS = InferenceSettings(chains=2, warmup=150, draws=200, hierarchical=False,
                             chain_method="vectorized", progress_bar=False)


@pytest.fixture(scope="module")
def fitted():
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].iloc[:3].reset_index(drop=True)
    data = simulate_dataset(table, 6.0, 15.0, n_impacts=25, noise_m=3e-4,
                            increment_scatter=0.05, seed=1, solver="closed_form")
    idata, summary, _, _ = infer(data, SETTINGS)
    return data, idata, summary


def test_predicted_shrinkage_matches_refits_and_the_ranking_holds(fitted):
    data, idata, summary = fitted
    candidates = design.default_candidates(data, n_impacts=25, points=4, confined=False)
    ranked = design.expected_information(idata.posterior, candidates, "K_v/K_z")
    assert len(ranked) == 16 and list(ranked["rank"]) == list(range(1, 17))
    # the predicted sd before the series is the posterior's own
    before = ranked.attrs["sd_before"]["K_v/K_z"]
    np.testing.assert_allclose(before, summary.loc["K_v/K_z", "sd"], rtol=1e-6)
    assert (ranked["sd_after_K_v_over_K_z"] < before).all()
    check = design.check_by_refit(data, SETTINGS, idata.posterior, ranked.iloc[[0, -1]],
                                  replications=2)
    per = check.groupby("candidate")[["predicted_sd", "realised_sd"]].mean()
    best, worst = ranked.iloc[0]["experiment_id"], ranked.iloc[-1]["experiment_id"]
    assert per.loc[best, "realised_sd"] < per.loc[worst, "realised_sd"], per
    ratio = per["realised_sd"] / per["predicted_sd"]
    assert ratio.between(0.7, 1.4).all(), per


def test_design_cli_writes_the_ranking_and_a_recommendation(fitted, tmp_path, capsys):
    data, idata, summary = fitted
    fit = tmp_path / "fit"
    write_dataset(data, fit / "data")
    idata.to_netcdf(str(fit / "posterior.nc"))
    assert main(["design", str(fit), "--out", str(tmp_path / "d"), "--draws", "8"]) == 0
    out = capsys.readouterr().out
    assert "run next:" in out
    table = pd.read_csv(tmp_path / "d" / "design.csv")
    assert {"eig_nats", "sd_after_K_v_over_K_z", "sd_after_K_v", "sd_after_K_z"} <= set(table)
    assert (tmp_path / "d" / "design.png").is_file()
    # candidates from a CSV; a bad impacts cell is refused with file, row and column
    candidates = design.default_candidates(data, points=2, confined=False)
    candidates.to_csv(tmp_path / "c.csv", index=False)
    assert main(["design", str(fit), "--out", str(tmp_path / "e"), "--candidates",
                 str(tmp_path / "c.csv"), "--draws", "4"]) == 0
    candidates = candidates.astype({"impacts": float})
    candidates.loc[1, "impacts"] = 2.5
    candidates.to_csv(tmp_path / "bad.csv", index=False)
    assert main(["design", str(fit), "--out", str(tmp_path / "f"), "--candidates",
                 str(tmp_path / "bad.csv")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv, row 3, column impacts" in err
    assert not (tmp_path / "f").exists()
    # confined candidates need lambda/D, which this unbounded fit lacks
    confined = design.default_candidates(data, points=4, confined=True)
    with pytest.raises(ValueError, match="lambda/D"):
        design.expected_information(idata.posterior, confined)
