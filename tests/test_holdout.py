"""Leave one set-up out: a series from the model the fit assumes lies inside its
predictive band; one from a bed with twice the friction does not."""

import numpy as np
import pandas as pd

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
    _, summary = hold_out(wrong, settings, [held], draws=400, say=lambda _: None)
    assert summary.loc[0, "inside_fraction"] < 0.5, summary
    assert summary.loc[0, "last_depth_m"] < summary.loc[0, "last_lo_m"]  # it sank less
