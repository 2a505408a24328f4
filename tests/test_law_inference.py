"""Drag laws in inference: each law's data are predicted best (leave-future-out) by
that law, its extra parameter is recovered, and on the paper's law the extended laws
reduce to it (n = 2 inside its interval, K_p compatible with 0, beta with 0)."""

import numpy as np
import pytest

from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.compare import compare_models
from granular_hammer.inference.fit import InferenceSettings, infer

KV, KZ = 6.0, 15.0
SETTINGS = InferenceSettings(chains=2, warmup=200, draws=200, hierarchical=False,
                             chain_method="vectorized", progress_bar=False, seed=3)


def _data(law, n_impacts=30, seed=5, **extra):
    table = replica_experiments()
    open_beds = table[table["container_diameter_m"].isna()]
    table = open_beds[open_beds["experiment_id"].isin(
        ["fig2a_h100", "fig2a_h400", "fig2b_d16", "fig2b_d50"])].reset_index(drop=True)
    return simulate_dataset(table, KV, KZ, n_impacts=n_impacts, noise_m=2e-4,
                            increment_scatter=0.03, seed=seed, solver="diffrax", law=law,
                            **extra)


def _inside(table, name, value):
    return table.loc[name, "hdi_3%"] <= value <= table.loc[name, "hdi_97%"]


@pytest.mark.parametrize("law, extra, name, truth", [
    ("power", {"law_parameters": {"n": 1.5}}, "n", 1.5),
    ("lateral+tip", {"law_parameters": {"K_p": 12.0}}, "K_p", 12.0),
], ids=["power", "lateral+tip"])
def test_each_law_is_preferred_on_its_own_data_and_recovers_its_parameter(law, extra, name,
                                                                            truth):
    data = _data(law, **extra)
    per, totals, fits = compare_models(data, SETTINGS, models=("lateral", law), fraction=0.5)
    lfo = totals.set_index("model")["elpd_lfo"]
    assert lfo[law] > lfo["lateral"] + 2.0, totals
    assert totals.set_index("model").loc[law, "lfo_rank"] == 1
    # the law's parameter is inside its prior's bounds, and the fits say so
    assert (totals["at_prior_bound"] == "").all() and (totals["lfo_at_prior_bound"] == "").all()
    import arviz as az

    table = az.summary(fits[law], var_names=[name, "K_z"], hdi_prob=0.94)
    assert _inside(table, name, truth), table
    assert _inside(table, "K_z", KZ), table


def test_on_the_paper_s_law_the_extended_laws_reduce_to_it():
    data = _data("lateral")
    from dataclasses import replace

    _, power, diag_power, _ = infer(data, replace(SETTINGS, law="power"))
    assert _inside(power, "n", 2.0), power.loc[["n"]]
    assert diag_power.divergences == 0
    _, tip, _, _ = infer(data, replace(SETTINGS, law="lateral+tip"))
    # K_p >= 0 by construction: compatible with 0 means its interval starts at ~0 and
    # the tip carries a negligible share of the resistance at the campaign's depths
    # (K_p d / (K_z z) with z ~ 2 d).
    assert tip.loc["K_p", "hdi_3%"] < 0.5, tip.loc[["K_p"]]
    assert tip.loc["K_p", "mean"] * 0.5 / KZ < 0.1, tip.loc[["K_p"]]
    assert _inside(tip, "K_z", KZ)
    assert np.isfinite(tip.loc["K_p", "r_hat"])
    _, hard, diag_hard, _ = infer(data, replace(SETTINGS, law="lateral+hardening"))
    assert _inside(hard, "beta", 0.0), hard.loc[["beta"]]
    assert hard.loc["beta", "sd"] < 0.05, hard.loc[["beta"]]
    assert diag_hard.divergences == 0


def test_a_hardening_bed_s_beta_is_recovered_and_the_paper_s_law_misses_it():
    """Data whose friction grows as N^0.4 with the blows: lateral+hardening recovers
    beta and K_z; the paper's law, which has no history term, has to bend K_z and the
    increment scatter to follow them."""
    from dataclasses import replace

    data = _data("lateral+hardening", law_parameters={"beta": 0.4})
    _, hard, diag, _ = infer(data, replace(SETTINGS, law="lateral+hardening"))
    assert _inside(hard, "beta", 0.4), hard.loc[["beta"]]
    assert _inside(hard, "K_z", KZ), hard.loc[["K_z"]]
    assert diag.divergences == 0 and diag.max_r_hat < 1.05
    _, lateral, _, _ = infer(data, SETTINGS)
    assert not _inside(lateral, "K_z", KZ), lateral.loc[["K_z"]]
    assert lateral.loc["increment_scatter", "mean"] > 2 * hard.loc["increment_scatter", "mean"]


@pytest.mark.slow
def test_lfo_prefers_the_hardening_law_on_its_own_data():
    per, totals, _ = compare_models(_data("lateral+hardening", law_parameters={"beta": 0.4}),
                                    SETTINGS,
                                    models=("lateral", "lateral+hardening"), fraction=0.5)
    lfo = totals.set_index("model")["elpd_lfo"]
    assert lfo["lateral+hardening"] > lfo["lateral"] + 2.0, totals
    row = totals.set_index("model").loc["lateral+hardening"]
    assert row["law_parameter"] == "beta"
    assert row["law_parameter_hdi_3%"] <= 0.4 <= row["law_parameter_hdi_97%"], totals


@pytest.mark.slow
def test_lfo_ranks_the_paper_s_law_at_the_top_on_its_own_data():
    """All three open-bed laws on data of the paper's law: the extended laws nest it,
    so they may tie, but none predicts the future blows better by more than noise."""
    per, totals, _ = compare_models(_data("lateral"), SETTINGS,
                                    models=("lateral", "power", "lateral+tip"))
    lfo = totals.set_index("model")["elpd_lfo"]
    assert lfo["lateral"] >= lfo.max() - 1.0, totals
    assert set(per.columns) >= {"lfo_lateral", "lfo_power", "lfo_lateral+tip"}
