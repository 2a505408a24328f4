"""Leave one set-up out: a series from the model the fit assumes lies inside its
predictive band; one from a bed with twice the friction does not."""

import numpy as np
import pandas as pd
import pytest

from granular_hammer.analysis.holdout import hold_out
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import Dataset
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings


def test_held_out_series_inside_its_band_and_a_wrong_bed_outside():
    table = replica_experiments()
    table = table[table["experiment_id"].isin(
        ["fig2a_h100", "fig2a_h200", "fig2a_h300", "fig2b_d25"])].reset_index(drop=True)
    same = simulate_dataset(table, 6.0, 15.0, n_impacts=25, noise_m=3e-4, seed=4)
    harder = simulate_dataset(table, 6.0, 30.0, n_impacts=25, noise_m=3e-4, seed=5)
    held = "fig2a_h200"
    impacts = pd.concat([same.impacts[same.impacts["experiment_id"] != held],
                         harder.impacts[harder.impacts["experiment_id"] == held]])
    wrong = Dataset(same.experiments, impacts.reset_index(drop=True))
    settings = InferenceSettings(chains=2, warmup=150, draws=150, progress_bar=False,
                                 chain_method="vectorized", model="unbounded")
    per_blow, summary = hold_out(same, settings, [held], draws=400, say=lambda _: None)
    assert summary.loc[0, "inside_fraction"] >= 0.8, summary
    assert len(per_blow) == 25 and np.all(per_blow["lo_m"] <= per_blow["hi_m"])
    # the target acceptance the fit's draws were taken at (0.95 after a retry)
    assert summary.loc[0, "fit_target_accept"] in (0.9, 0.95)
    _, summary = hold_out(wrong, settings, [held], draws=400, say=lambda _: None)
    assert summary.loc[0, "inside_fraction"] < 0.5, summary
    assert summary.loc[0, "last_depth_m"] < summary.loc[0, "last_lo_m"]  # it sank less


def _two_preparations():
    table = replica_experiments()
    table = table[table["experiment_id"].isin(["fig2a_h100", "fig2a_h200", "fig4_dD40"])]
    table = table.reset_index(drop=True)
    again = table[table["experiment_id"] == "fig2a_h200"].copy()
    again["experiment_id"] = "fig2a_h200_seed2"
    again["bulk_density_kg_m3"] *= 1.02  # another preparation of the same bed
    again["initial_depth_m"] *= 1 + 1e-15  # as a DEM writes its z0: rounding apart
    table = pd.concat([table, again], ignore_index=True)
    return simulate_dataset(table, 6.0, 15.0, n_impacts=5, seed=1)


def test_a_set_up_is_what_the_experimenter_chooses_not_the_preparation():
    from granular_hammer.analysis.holdout import same_setup

    data = _two_preparations()
    assert same_setup(data, "fig2a_h200") == ["fig2a_h200", "fig2a_h200_seed2"]
    assert same_setup(data, "fig2a_h100") == ["fig2a_h100"]
    assert same_setup(data, "fig4_dD40") == ["fig4_dD40"]  # a container: not the open beds


class Stop(Exception):
    """Raised by the fake fit once it has recorded what it was given."""


@pytest.fixture
def trained(monkeypatch):
    """The experiment ids of every hold-out fit (each stops with :class:`Stop`)."""
    import granular_hammer.analysis.holdout as holdout

    seen = []

    def fake_infer(train, settings):
        seen.append(tuple(train.experiment_ids))
        raise Stop

    monkeypatch.setattr(holdout, "infer", fake_infer)
    return seen


def test_leaving_a_set_up_out_leaves_out_its_other_preparations(trained):
    import granular_hammer.analysis.holdout as holdout

    data = _two_preparations()
    settings = InferenceSettings(progress_bar=False)
    for leave, expected in (("setup", ("fig2a_h100", "fig4_dD40")),
                            ("series", ("fig2a_h100", "fig4_dD40", "fig2a_h200_seed2"))):
        with pytest.raises(Stop):
            holdout.hold_out(data, settings, ["fig2a_h200"], leave=leave, say=lambda _: None)
        assert trained[-1] == expected, leave
    with pytest.raises(ValueError, match="leave"):
        holdout.hold_out(data, settings, ["fig2a_h200"], leave="bed")


def test_leaving_a_diameter_out_leaves_out_every_series_with_that_impactor(trained):
    """--leave diameter: a new impactor is predicted from fits of the other diameters
    only; a series whose diameter every series shares is not predicted."""
    import granular_hammer.analysis.holdout as holdout
    table = replica_experiments()
    table = table[table["experiment_id"].isin(
        ["fig2a_h100", "fig2a_h200", "fig2b_d16", "fig2b_d50"])].reset_index(drop=True)
    data = simulate_dataset(table, 6.0, 15.0, n_impacts=5, seed=1)
    d = data.experiments.set_index("experiment_id")["impactor_diameter_m"]
    assert d["fig2a_h100"] == d["fig2a_h200"] and d.nunique() == 3  # two impactors alike
    assert holdout.left_out_with(data, "fig2a_h100", "diameter") == ("fig2a_h100",
                                                                     "fig2a_h200")
    assert holdout.left_out_with(data, "fig2b_d16", "diameter") == ("fig2b_d16",)
    with pytest.raises(Stop):
        holdout.hold_out(data, InferenceSettings(progress_bar=False), ["fig2a_h200"],
                         leave="diameter", say=lambda _: None)
    assert trained[-1] == ("fig2b_d16", "fig2b_d50")
    one = data.experiments[data.experiments["experiment_id"].isin(["fig2a_h100", "fig2a_h200"])]
    alike = Dataset(one.reset_index(drop=True),
                    data.impacts[data.impacts["experiment_id"].isin(one["experiment_id"])]
                    .reset_index(drop=True))
    said = []
    per_blow, summary = holdout.hold_out(alike, InferenceSettings(progress_bar=False),
                                         leave="diameter", say=said.append)
    assert summary.empty and "every series shares its impactor diameter" in said[0], said
