"""A small simulation-based calibration: on data with impact-to-impact noise the
process-noise model's 94% intervals cover the truth at about their nominal rate,
the measurement-only model's do not (benchmarks/sbc.py, run small; the committed
larger run is in benchmarks/results/sbc/)."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent.parent / "benchmarks"))

import sbc  # noqa: E402

REPLICATIONS = 20


@pytest.mark.slow
# Process noise plus photo error can make a measured depth drop by more than the data
# checks expect of photo error alone; they warn, and here that is the point.
@pytest.mark.filterwarnings("ignore::granular_hammer.data.DataWarning")
# One chain per fit (reuses the compiled sampler): ArviZ's R-hat is then undefined.
@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:Shape validation failed")
def test_small_sbc_process_noise_covers_measurement_only_does_not(tmp_path):
    frame = sbc.run(replications=REPLICATIONS, n_impacts=20, warmup=150, draws=150, chains=1,
                    thin=1, seed=7, out=tmp_path)
    ratio = frame[frame.parameter == "K_v_over_K_z"]
    process = ratio[ratio.model == "process"]
    measurement = ratio[ratio.model == "measurement"]
    print(sbc.coverage_table(frame).to_string())  # shown with -s, and on failure
    n = len(process)
    # A few prior draws are refused by the data checks (a depth above z0) and skipped.
    assert n >= 15, n
    # Nominal 0.94: with n >= 15 replications, P(coverage < 0.70) is below 0.1%
    # (measured with this seed: 16 of 19).
    assert process.in94.mean() >= 0.70, process.in94.mean()
    # The measurement-only model treats a random walk as precise: it under-covers
    # (0.46 in the committed 26-replication run, 4 of 19 with this seed).
    assert measurement.in94.mean() <= 0.75, measurement.in94.mean()
    assert process.in94.mean() - measurement.in94.mean() >= 0.2
    # Ranks of the truth among the posterior draws: not piled at the ends for the
    # calibrated model (a U-shape is what over-confidence looks like).
    extreme = ((process["rank"] == 0) | (process["rank"] == process["n_draws"])).mean()
    assert extreme <= 0.15, extreme
