"""Rebound against set, computed from a DEM campaign's own records."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from granular_hammer.cli import main
from granular_hammer.dem import measures

ROOT = Path(__file__).parent.parent


def _state(depths, deepest, z0=0.02, surface=0.1):
    return {"depths_m": depths, "deepest_m": deepest, "surface_m": surface,
            "tip0_z_m": surface - z0, "penetration_seconds": [0.01] * len(depths)}


def test_blow_table_sets_and_rebounds_by_hand():
    """Blow 1's set counts from the starting depth; rebound = deepest - rest."""
    state = _state([0.025, 0.027, 0.0275], [0.026, 0.0285, 0.0285])
    table = measures.blow_table({"s": state})
    np.testing.assert_allclose(table["set_m"], [0.005, 0.002, 0.0005], atol=1e-15)
    np.testing.assert_allclose(table["rebound_m"], [0.001, 0.0015, 0.001], atol=1e-15)
    np.testing.assert_allclose(table["rebound_over_set"], [0.2, 0.75, 2.0], rtol=1e-9)
    assert table["peak_force_n"].isna().all()  # not recorded by this state
    summary = measures.rebound_summary(table)  # the last third of three blows: blow 3
    row = summary.iloc[0]
    assert row.blows == "3-3" and row.median_rebound_over_set == pytest.approx(2.0)
    assert row.elastic_dominated and row.share_rebound_above_set == 1.0


def test_a_blow_that_sets_nothing_has_an_infinite_ratio_and_a_plastic_series_is_not_flagged():
    table = measures.blow_table({"s": _state([0.03, 0.03], [0.031, 0.0301])})
    assert math.isinf(table["rebound_over_set"].iloc[1])
    # set and rebound both below the resolution: no ratio, counted neither way; the
    # series' median is taken over the blows that moved
    still = _state([0.03, 0.03 + 2e-7, 0.0302, 0.0302 + 1e-7],
                   [0.0305, 0.03 + 4e-7, 0.03025, 0.0302 + 3e-7])
    table = measures.blow_table({"s": still})
    ratio = table["rebound_over_set"].to_numpy()
    assert math.isnan(ratio[1]) and math.isnan(ratio[3])
    np.testing.assert_allclose(ratio[2], 0.05e-3 / (0.0302 - 0.03 - 2e-7), rtol=1e-9)
    row = measures.rebound_summary(table, fraction=1.0).iloc[0]
    assert row.median_rebound_over_set == pytest.approx(np.median([0.5e-3 / 0.01, ratio[2]]))
    assert row.share_rebound_above_set == 0.0 and not row.elastic_dominated
    plastic = measures.blow_table({"p": _state([0.03, 0.035, 0.038], [0.0301, 0.0351, 0.0381])})
    assert not measures.rebound_summary(plastic)["elastic_dominated"].iloc[0]


def test_a_tip_that_rose_after_its_first_stop_and_came_back_down_is_not_plastic():
    """Resting at its deepest point (no rebound) with the tip 2 mm above its rest after
    the first stop, against sets of 0.5-5 mm: the rise, not the rebound, judges it."""
    depths = [0.025, 0.027, 0.0275]
    state = _state(depths, depths)  # rebound 0
    state["depth_after_stop_m"] = [{"2.5 ms": z - 0.002, "40 ms": None} for z in depths]
    table = measures.blow_table({"s": state})
    np.testing.assert_allclose(table["rise_after_stop_m"], [0.002] * 3, rtol=1e-9)
    row = measures.rebound_summary(table).iloc[0]  # blow 3: set 0.5 mm
    assert row.median_rebound_over_set == 0.0
    assert row.median_motion_over_set == pytest.approx(4.0) and row.elastic_dominated
    # the least depth after the stop, where recorded, beats the lags' (a lower bound)
    state["shallowest_after_stop_m"] = [z - 0.003 for z in depths]
    np.testing.assert_allclose(measures.blow_table({"s": state})["rise_after_stop_m"],
                               [0.003] * 3, rtol=1e-9)
    del state["shallowest_after_stop_m"]
    # without the record the rebound alone judges (and finds nothing)
    del state["depth_after_stop_m"]
    row = measures.rebound_summary(measures.blow_table({"s": state})).iloc[0]
    assert math.isnan(row.median_motion_over_set) and not row.elastic_dominated


def test_provenance_and_states_give_the_same_summary_and_the_readme_shows_it():
    """The shipped campaign's rebound table, as the README prints it, is what the
    package computes from the campaign's states; provenance.json + impacts.csv (what
    `report` reads) give the same numbers."""
    folder = ROOT / "data" / "dem"
    from_states = measures.folder_summary(folder)
    provenance = json.loads((folder / "provenance.json").read_text())
    import pandas as pd

    impacts = pd.read_csv(folder / "impacts.csv")
    depths = {e: g.sort_values("impact")["depth_m"].to_numpy()
              for e, g in impacts.groupby("experiment_id")}
    from_provenance = measures.rebound_summary(measures.blow_table(provenance["series"],
                                                                   depths))
    merged = from_states.merge(from_provenance, on="experiment_id")
    assert len(merged) == len(from_states) == 8
    np.testing.assert_allclose(merged["median_rebound_over_set_x"],
                               merged["median_rebound_over_set_y"], rtol=1e-6)
    assert measures.rebound_markdown(from_states) in (ROOT / "README.md").read_text()
    assert measures.rebound_markdown(from_states) in (folder / "README.md").read_text()
    assert from_states["elastic_dominated"].all()


def test_report_on_the_shipped_campaign_says_it_bounces_and_is_not_converged(tmp_path):
    out = tmp_path / "report"
    assert main(["report", str(ROOT / "data" / "dem"), "--out", str(out)]) == 0
    page = (out / "report.md").read_text()
    assert "8 of 8 series are dominated by elastic rebound" in page
    assert "This campaign is not shown converged" in page
    assert "Not a resistance for" in page
    assert measures.rebound_markdown(measures.folder_summary(ROOT / "data" / "dem")) in page


def test_the_blow_measurement_reads_a_constant_force_as_mechanics_says():
    """A constant grain force F on a mass m thrown down at v_i stops it after
    t = v_i / a (a = F/m - g), over v_i^2 / (2 a): impulse F t, work F v_i^2 / (2 a),
    and the work equals the loss of kinetic plus potential energy (energy_check 1).
    Then it rests on the grains (F = m g); the drag the protocol adds is removed."""
    from granular_hammer.dem.blow import measure

    m, g, v_i, force = 0.03, 9.81, 0.5, 3.0
    a = force / m - g
    stop = v_i / a
    t = np.linspace(0.0, 3 * stop, 30001)
    loading = t <= stop
    v = np.where(loading, -v_i + a * t, 0.0)
    z = np.where(loading, 0.05 - v_i * t + 0.5 * a * t**2, 0.05 - v_i**2 / (2 * a))
    grains = np.where(loading, force, m * g)
    drag = 0.7  # kg/s, on after the stop: the total force then holds -drag * v
    total = grains - m * g - np.where(t > stop, drag * v, 0.0)
    record = measure(np.column_stack([t, z, v, total]), m, g, drag, stop, v_i, t[-1])
    assert record["z_deepest"] == pytest.approx(0.05 - v_i**2 / (2 * a), abs=1e-9)
    assert record["impulse_loading_n_s"] == pytest.approx(force * stop, rel=1e-3)
    assert record["work_loading_j"] == pytest.approx(force * v_i**2 / (2 * a), rel=1e-3)
    assert record["energy_check"] == pytest.approx(1.0, abs=2e-3)
    assert record["peak_force_n"] == pytest.approx(force)
    assert record["work_returned_j"] == pytest.approx(0.0, abs=1e-9)


def test_heights_after_the_first_stop_read_the_last_sample_at_each_lag():
    """On a trace sampled every 0.1 ms, z = t: the height a lag after a stop at 1.3 ms is
    the last sample at or before it; a lag past the rest rule's end has none."""
    from granular_hammer.dem.blow import STOP_LAGS_S, heights_after

    t = np.arange(0.0, 0.03, 1e-4)
    trace = np.column_stack([t, t, np.zeros_like(t), np.zeros_like(t)])
    got = heights_after(trace, 1.3e-3, rest_s=0.02)
    for lag, z in zip(STOP_LAGS_S, got, strict=True):
        if 1.3e-3 + lag > 0.02:
            assert z is None
        else:
            assert z == pytest.approx(np.floor((1.3e-3 + lag) / 1e-4 + 1e-9) * 1e-4)
    assert got[:3] != [None] * 3 and got[-1] is None
