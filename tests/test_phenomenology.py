"""The paper's phenomenological analysis: master-curve fits, A and B, alpha, report."""

import math
import shutil

import numpy as np
import pandas as pd
import pytest

import granular_hammer as gh
from granular_hammer.analysis.phenomenology import (
    fit_dataset,
    fit_series,
    fit_through_origin,
    master_curve,
    scaling_prefactors,
)
from granular_hammer.analysis.resistance import (
    resistance_per_blow,
    resistance_scaling,
    resistance_scaling_without_each,
)
from granular_hammer.cli import main
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import Dataset, write_dataset
from granular_hammer.data.synthetic import simulate_dataset

KV, KZ = 6.0, 15.0


def test_fit_series_recovers_master_curve_parameters():
    rng = np.random.default_rng(0)
    n = np.arange(1, 101, dtype=float)
    truth = {"z_c": 0.04, "n_c": 6.0, "alpha": 0.2}
    noise = 2e-4
    depth = 0.05 + master_curve(n, truth["z_c"], truth["n_c"], truth["alpha"])
    depth += noise * rng.standard_normal(n.size)
    fit = fit_series(n, depth, 0.05, free_alpha=True)
    assert abs(fit.crossover_depth - truth["z_c"]) < 4 * fit.crossover_depth_sd
    assert abs(fit.crossover_impacts - truth["n_c"]) < 4 * fit.crossover_impacts_sd
    assert abs(fit.alpha - truth["alpha"]) < 4 * fit.alpha_sd
    assert fit.residual_sd == pytest.approx(noise, rel=0.3)
    fixed = fit_series(n, 0.05 + master_curve(n, 0.04, 6.0), 0.05)
    assert fixed.alpha == pytest.approx(1 / 3)
    assert fixed.crossover_depth == pytest.approx(0.04, rel=1e-6)


def test_fit_series_refuses_too_short_series():
    with pytest.raises(ValueError, match="at least 4"):
        fit_series([1, 2, 3], [0.051, 0.052, 0.053], 0.05, free_alpha=True)


def test_fit_through_origin_matches_closed_form_and_inflates_for_scatter():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    fit = fit_through_origin(x, 2.5 * x)
    assert fit.slope == pytest.approx(2.5) and fit.slope_sd == pytest.approx(0.0, abs=1e-12)
    y = 2.5 * x + np.array([0.1, -0.2, 0.15, -0.05])
    loose = fit_through_origin(x, y, np.full(4, 1e-3))  # sd far below the scatter
    expected = np.sum(x * y) / np.sum(x * x)
    residual_var = np.sum((y - expected * x) ** 2) / 3 / np.sum(x * x)
    assert loose.slope == pytest.approx(expected)
    assert loose.slope_sd == pytest.approx(math.sqrt(residual_var))


def _master_curve_campaign(experiments: pd.DataFrame, n_impacts: int, noise: float, seed=0):
    """Series that follow the master curve with the paper's z_c and N_c exactly."""
    rng = np.random.default_rng(seed)
    rows = []
    for _, row in experiments.iterrows():
        e = gh.Experiment(row.impactor_diameter_m, row.impactor_mass_kg, row.hammer_mass_kg,
                          row.drop_height_m, row.bulk_density_kg_m3)
        z_c, n_c = float(e.crossover_depth(KV, KZ)), float(e.crossover_impacts(KV, KZ))
        n = np.arange(1, n_impacts + 1)
        depth = row.initial_depth_m + master_curve(n, z_c, n_c) + noise * rng.standard_normal(
            n.size)
        rows += [{"experiment_id": row.experiment_id, "impact": int(k), "depth_m": float(z)}
                 for k, z in zip(n, depth, strict=True)]
    return Dataset(experiments, pd.DataFrame(rows))


def test_scaling_fits_recover_A_and_B_of_the_paper_identification():
    # z_c = sqrt(3) v_i T0 and N_c = sqrt(3) T0 v_i / L0 give A = sqrt(3 K_v/K_z) and
    # B = 2 sqrt(3) sqrt(K_v^3/K_z); the pipeline (fits, then scaling) must return them.
    experiments = replica_experiments()
    experiments = experiments[experiments["container_diameter_m"].isna()].reset_index(drop=True)
    table = fit_dataset(_master_curve_campaign(experiments, 80, noise=3e-4))
    fits = scaling_prefactors(table)
    a_true, b_true = math.sqrt(3 * KV / KZ), 2 * math.sqrt(3) * math.sqrt(KV**3 / KZ)
    assert abs(fits.A.slope - a_true) < 3 * fits.A.slope_sd, (fits.A, a_true)
    assert abs(fits.B.slope - b_true) < 3 * fits.B.slope_sd, (fits.B, b_true)
    assert abs(fits.ratio - KV / KZ) < 3 * fits.ratio_sd
    assert abs(fits.inertial - KV) < 3 * fits.inertial_sd
    assert abs(fits.friction - KZ) < 3 * fits.friction_sd


def test_ode_data_fix_K_z_through_the_late_regime_but_bias_the_early_one():
    """A and B from data simulated with the ODE model itself (shallow start, 300 blows,
    noise-free). The identification K_z = 3 B / (2 A^3) uses only the N^(1/3) regime,
    which the model obeys exactly (z_N^3 - z_0^3 = 3 N m v_i^2 / (2 K_z rho g d) when
    z_N >> z_0): it returns the true K_z within its sd. A = sqrt(3 K_v/K_z) alone rests
    on the paper's early increment z_N - z_{N-1} = L0, but the model's first blows go
    L0 ln(drag / friction) deep (tests/test_model.py): A and K_v/K_z come out biased
    low, by far more than their sd. The master-curve identification is a scaling
    argument, not an estimator of K_v/K_z; the ODE posterior is."""
    experiments = replica_experiments()
    experiments = experiments[experiments["container_diameter_m"].isna()].reset_index(drop=True)
    experiments["initial_depth_m"] = 0.002
    data = simulate_dataset(experiments, KV, KZ, n_impacts=300, noise_m=0.0,
                            solver="closed_form")
    fits = scaling_prefactors(fit_dataset(data))
    assert abs(fits.friction - KZ) < 2 * fits.friction_sd, (fits.friction, fits.friction_sd)
    assert fits.friction_sd < 0.15 * KZ
    assert fits.ratio + 5 * fits.ratio_sd < KV / KZ, (fits.ratio, fits.ratio_sd)
    assert fits.A.slope + 5 * fits.A.slope_sd < math.sqrt(3 * KV / KZ)


def test_alpha_one_third_unbounded_and_lower_when_confined():
    # The ODE model itself (closed form), deep series from a shallow start so that
    # z_N >> z_0 as the paper's N^(1/3) argument assumes.
    base = dict(impactor_diameter_m=0.033, impactor_mass_kg=0.21, hammer_mass_kg=0.209,
                drop_height_m=0.255, bulk_density_kg_m3=1550.0, initial_depth_m=0.002)
    experiments = pd.DataFrame([
        {"experiment_id": "open", **base, "container_diameter_m": np.nan},
        {"experiment_id": "walls35", **base, "container_diameter_m": 0.033 / 0.35},
        {"experiment_id": "walls40", **base, "container_diameter_m": 0.033 / 0.40},
    ])
    lam = np.array([np.nan, 0.25 * 0.033 / 0.35, 0.25 * 0.033 / 0.40])
    data = simulate_dataset(experiments, KV, KZ, janssen_length=lam, n_impacts=400,
                            noise_m=0.0, solver="closed_form")
    table = fit_dataset(data).set_index("experiment_id")
    assert abs(table.loc["open", "alpha"] - 1 / 3) < 0.02
    for exp_id in ("walls35", "walls40"):
        assert table.loc[exp_id, "alpha"] < 0.25
        assert table.loc[exp_id, "alpha"] + 3 * table.loc[exp_id, "alpha_sd"] < 1 / 3


def _open_bed_series(heights, n_impacts=30):
    exps = replica_experiments()
    row = exps[exps["container_diameter_m"].isna()].iloc[[0]]
    rows = pd.concat([row] * len(heights), ignore_index=True)
    rows["experiment_id"] = [f"h{h:g}" for h in heights]
    rows["drop_height_m"] = heights
    return rows


def _hardening_depths(exps, beta, n_impacts=30, gamma=0.0):
    """Series blow by blow from the closed form with the friction K_z N^beta at blow
    N: a bed that hardens with the blows; with ``gamma``, times (h / h_mean)^gamma
    (h_mean geometric): a friction that grows with the blow energy as well."""
    import jax

    from granular_hammer.data.schema import experiment_fields
    from granular_hammer.physics.closed_form import closed_form_rest_depth
    from granular_hammer.physics.parameters import Experiment, Prefactors

    rows = []
    h_mean = np.exp(np.mean(np.log(exps["drop_height_m"].to_numpy(float))))
    for _, exp in exps.iterrows():
        experiment = Experiment(**experiment_fields(exp))
        z = float(exp["initial_depth_m"])
        kz = KZ * (float(exp["drop_height_m"]) / h_mean) ** gamma
        for n in range(1, n_impacts + 1):
            z, ok = closed_form_rest_depth(z, experiment, Prefactors(KV, kz * n**beta))
            assert bool(ok)
            z = float(jax.device_get(z))
            rows.append({"experiment_id": exp["experiment_id"], "impact": n, "depth_m": z})
    return Dataset(exps, pd.DataFrame(rows), "hardening")


def test_resistance_scaling_recovers_the_law_the_depths_were_made_with():
    """Against the closed form (exact depths, three drop heights): the paper's
    lateral law gives alpha = 2, beta = 0 and its K_z, K_v (to 1e-3), with and
    without the weight; the power law z^3 gives alpha = 3; a friction that grows as
    N^0.5 at blow N gives beta = 0.5. Confined series are left out, one open series
    is not enough, a photo error is flagged in the docs, not here."""
    exps = _open_bed_series([0.05, 0.2, 0.8])
    lateral = simulate_dataset(exps, KV, KZ, n_impacts=30, solver="closed_form")
    fit = resistance_scaling(lateral, weight=False)
    assert fit.n_series == 3 and fit.n_blows == 90 and fit.excluded == 0 and fit.at_bound == ""
    assert fit.converged
    assert fit.alpha == pytest.approx(2.0, abs=1e-3) and fit.beta == pytest.approx(0.0, abs=1e-3)
    assert fit.friction == pytest.approx(KZ, rel=1e-3)
    assert fit.inertial == pytest.approx(KV, rel=1e-3)
    assert fit.residual_sd < 1e-6 and 0.5 < fit.correlation < 1.0
    heavy = simulate_dataset(exps, KV, KZ, n_impacts=30, solver="closed_form",
                             include_weight=True)
    fit = resistance_scaling(heavy, weight=True)
    assert fit.alpha == pytest.approx(2.0, abs=1e-3) and fit.beta == pytest.approx(0.0, abs=1e-3)
    assert fit.friction == pytest.approx(KZ, rel=1e-3)
    power = simulate_dataset(exps, KV, KZ, n_impacts=30, solver="diffrax", law="power",
                             law_parameters={"n": 3.0})
    fit = resistance_scaling(power, weight=False)
    assert fit.alpha == pytest.approx(3.0, abs=1e-3) and fit.beta == pytest.approx(0.0, abs=1e-3)
    assert fit.friction == pytest.approx(KZ, rel=1e-3)
    hardening = _hardening_depths(exps, 0.5)
    fit = resistance_scaling(hardening, weight=False)
    assert fit.beta == pytest.approx(0.5, abs=1e-3) and fit.alpha == pytest.approx(2.0, abs=1e-3)
    assert fit.inertial == pytest.approx(KV, rel=1e-3)
    from granular_hammer.viz.report.scaling_text import scaling_paragraph as _scaling_paragraph

    each = resistance_scaling_without_each(hardening, weight=False)
    assert sorted(each) == sorted(exps["experiment_id"])
    assert all(f.n_series == 2 and f.beta == pytest.approx(0.5, abs=1e-3) for f in each.values())
    per_series = resistance_scaling(hardening, weight=False, history="series")
    text = " ".join(_scaling_paragraph(fit, each, per_series))
    assert "**beta = 0.50 ± 0.00**" in text and "depends on the blows taken" in text
    assert f"fits worse: AIC {per_series.aic - fit.aic:+.1f}" in text
    assert "beta = 0.50 ± 0.00 without h0.05" in text
    assert "no dependence on the blows" in " ".join(
        _scaling_paragraph(resistance_scaling(lateral, weight=False)))
    assert "not done" in " ".join(_scaling_paragraph(None))
    # the alternative, a prefactor per series (the set-up, not the blows taken): worse
    # on the hardening bed, exact (and better) on series of different K_z
    assert np.isnan(per_series.beta) and per_series.aic > fit.aic + 50
    kz = np.array([10.0, 15.0, 22.0])
    mixed = simulate_dataset(exps, KV, kz, n_impacts=30, solver="closed_form")
    own = resistance_scaling(mixed, weight=False, history="series")
    assert own.alpha == pytest.approx(2.0, abs=1e-3)
    assert own.friction == pytest.approx(np.exp(np.mean(np.log(kz))), rel=1e-3)
    assert own.aic < resistance_scaling(mixed, weight=False).aic - 50
    with pytest.raises(ValueError, match="history"):
        resistance_scaling(mixed, history="energy")
    # the blows and the blow energy together (E ~ h here): each exponent recovered,
    # K at the mean energy; on a bed that hardens with the blows alone gamma = 0
    both = resistance_scaling(_hardening_depths(exps, 0.5, gamma=0.7), weight=False,
                              history="blows+energy")
    assert both.beta == pytest.approx(0.5, abs=1e-3)
    assert both.gamma == pytest.approx(0.7, abs=1e-3)
    assert both.alpha == pytest.approx(2.0, abs=1e-3)
    assert both.friction == pytest.approx(KZ, rel=1e-3)
    plain = resistance_scaling(hardening, weight=False, history="blows+energy")
    assert plain.gamma == pytest.approx(0.0, abs=1e-3)
    assert plain.beta == pytest.approx(0.5, abs=1e-3)
    assert np.isnan(fit.gamma) and np.isnan(per_series.gamma)
    text = " ".join(_scaling_paragraph(fit, each, per_series, plain))
    assert f"gamma = {plain.gamma:.2f} ± {plain.gamma_sd:.2f}" in text, text
    # with a scatter of 3 % per advance the truth is within 3 sd of the fit
    rng = np.random.default_rng(1)
    noisy = hardening.impacts.copy()
    for exp_id, group in noisy.groupby("experiment_id"):
        z0 = float(exps.loc[exps.experiment_id == exp_id, "initial_depth_m"].iloc[0])
        steps = np.diff(np.r_[z0, group["depth_m"].to_numpy()])
        steps *= np.exp(0.03 * rng.standard_normal(steps.size))
        noisy.loc[group.index, "depth_m"] = z0 + np.cumsum(steps)
    fit = resistance_scaling(Dataset(exps, noisy, "noisy"), weight=False)
    assert abs(fit.beta - 0.5) < 3 * fit.beta_sd and abs(fit.alpha - 2.0) < 3 * fit.alpha_sd
    assert 0 < fit.beta_sd < 0.2
    # one open series cannot separate depth from blows; confined ones do not count
    tubes = exps.copy()
    tubes.loc[1:, "container_diameter_m"] = 2.0 * tubes["impactor_diameter_m"].iloc[0]
    boxed = simulate_dataset(tubes, KV, KZ, janssen_length=np.where(
        tubes["container_diameter_m"].notna(), 0.25 * tubes["container_diameter_m"], np.nan),
        n_impacts=30, solver="closed_form")
    assert resistance_scaling(boxed) is None


def test_resistance_per_blow_recovers_the_friction_law_from_the_depths_alone():
    """Energy balance against the model's own exact depths (closed form, drag made
    negligible: K_v = 0.01, an inertial length of metres): over each span the
    effective K_z must be the lateral law's K_z (to 0.5 %, the share drag still
    takes), and for the Janssen-like law K_z 3 lambda^3 (e^(z_b/lambda) -
    e^(z_a/lambda)) / (z_b^3 - z_a^3), the work of its friction; the local exponent
    is 2 for the lateral law (to 0.02, drag's share) and grows with depth for the
    Janssen-like one."""
    exps = replica_experiments()
    exps = exps[exps["experiment_id"].isin(["fig2b_d25", "fig4_dD40"])].reset_index(drop=True)
    lam = np.where(exps["container_diameter_m"].notna(), 0.25 * exps["container_diameter_m"],
                   np.nan)
    data = simulate_dataset(exps, 0.01, KZ, janssen_length=lam, n_impacts=60,
                            solver="closed_form")
    spans = resistance_per_blow(data)
    assert list(spans.groupby("experiment_id").size()) == [3, 3]
    assert spans.groupby("experiment_id")["last"].max().tolist() == [60, 60]
    open_ = spans[spans.experiment_id == "fig2b_d25"]
    np.testing.assert_allclose(open_["K_z_eff"], KZ, rtol=5e-3)
    np.testing.assert_allclose(open_["exponent"].iloc[1:], 2.0, atol=0.02)
    boxed = spans[spans.experiment_id == "fig4_dD40"]
    length = float(lam[exps["experiment_id"] == "fig4_dD40"][0])
    za, zb = boxed["depth_from_m"].to_numpy(), boxed["depth_to_m"].to_numpy()
    work = 3 * length**3 * (np.exp(zb / length) - np.exp(za / length)) / (zb**3 - za**3)
    np.testing.assert_allclose(boxed["K_z_eff"], KZ * work, rtol=5e-3)
    exponents = boxed["exponent"].to_numpy()[1:]
    assert exponents[0] > 2.5 and exponents[1] > exponents[0]
    assert ((spans["depth_m"] > spans["depth_from_m"])
            & (spans["depth_m"] < spans["depth_to_m"])).all()
    # a series shorter than the spans asked for: left out, or cut into fewer spans
    short = Dataset(data.experiments, data.impacts[data.impacts["impact"] <= 2], "short")
    assert resistance_per_blow(short).empty
    assert list(resistance_per_blow(short, short="fewer")["last"]) == [1, 2, 1, 2]
    with pytest.raises(ValueError, match="short"):
        resistance_per_blow(short, short="pad")
    # a span that did not advance gives NaN, not a division by zero
    flat = data.impacts.copy()
    flat.loc[flat.experiment_id == "fig2b_d25", "depth_m"] = float(
        exps.loc[exps.experiment_id == "fig2b_d25", "initial_depth_m"].iloc[0])
    spans = resistance_per_blow(Dataset(data.experiments, flat, "flat"))
    assert spans[spans.experiment_id == "fig2b_d25"][["K_z_eff", "exponent"]].isna().all().all()


def _tiny(tmp_path):
    table = replica_experiments()
    keep = ["fig2a_h100", "fig2a_h300", "fig2b_d16", "fig2b_d40", "fig2c_plastic",
            "fig2c_steel", "fig2c_glass", "fig4_dD40"]
    exps = table[table["experiment_id"].isin(keep)].reset_index(drop=True)
    lam = np.where(exps["experiment_id"] == "fig4_dD40", 0.25 * exps["container_diameter_m"],
                   np.nan)
    data = simulate_dataset(exps, KV, KZ, janssen_length=lam, n_impacts=25, noise_m=3e-4,
                            seed=2, solver="closed_form")
    return write_dataset(data, tmp_path / "data")


def test_report_cli_writes_every_figure_and_table(tmp_path, capsys):
    data = _tiny(tmp_path)
    out = tmp_path / "report"
    assert main(["report", str(data), "--out", str(out)]) == 0
    for name in ("phenomenology.csv", "report.md", "fig1b_series.png", "fig2a_energy.png",
                 "fig2b_diameter.png", "fig2c_density.png", "fig3a_master_curve.png",
                 "fig3bc_scaling.png", "fig4_confinement.png", "resistance.csv",
                 "resistance.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    table = pd.read_csv(out / "phenomenology.csv")
    assert list(table.columns[:7]) == ["experiment_id", "z_c_m", "z_c_m_sd", "N_c", "N_c_sd",
                                       "alpha", "alpha_sd"]
    assert len(table) == 8 and table["z_c_m"].notna().all()
    page = (out / "report.md").read_text()
    assert "A = " in page and "B = " in page and "![confinement](fig4_confinement.png)" in page
    assert "## 4. The resistance each series met" in page
    assert "![resistance](resistance.png)" in page
    assert "**Depth or blows?**" in page and "beta = " in page
    assert "left out in turn: beta from " in page  # 7 open series: a range, not a list
    spans = pd.read_csv(out / "resistance.csv")
    assert set(spans["experiment_id"]) == set(table["experiment_id"]) and len(spans) == 3 * 8
    assert "wrote" in capsys.readouterr().out


def test_report_refuses_bad_data_and_writes_nothing(tmp_path, capsys):
    data = _tiny(tmp_path)
    impacts = (data / "impacts.csv").read_text().splitlines()
    impacts[3] = impacts[3].rsplit(",", 1)[0] + ",abc"
    (data / "impacts.csv").write_text("\n".join(impacts) + "\n")
    out = tmp_path / "report"
    assert main(["report", str(data), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "impacts.csv" in err and "row 4" in err and "depth_m" in err
    assert not out.exists()


@pytest.mark.parametrize("name, content, expected", [
    ("provenance.json", "{not json", "provenance.json: not valid JSON: Expecting property name "
     "enclosed in double quotes at line 1, column 2"),
    ("provenance.json", "[1, 2]", "provenance.json: must hold a JSON object"),
    ("provenance.json", '{"series": {"a": {"wall_clock_s": [1, true]}}}',
     "provenance.json: field series.a.wall_clock_s must be a list of numbers"),
    ("provenance.json", '{"material": 5}', "provenance.json: field material must be a JSON object"),
    ("checks.json", '{"repose": {"mu": null}}', "checks.json: field repose.mu must be a number"),
    ("truth.json", '{"K_v": "4.5"}', "truth.json: field K_v must be a number"),
    ("truth.json", b"\xff\xfe", "truth.json: not UTF-8 text"),
])
def test_report_refuses_a_malformed_side_file_and_writes_nothing(tmp_path, capsys, name,
                                                                 content, expected):
    """The JSON files beside the data (what a DEM run or a simulation left there) are
    checked before anything is written, with the file and the field named."""
    data = _tiny(tmp_path)
    path = data / name
    path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    out = tmp_path / "report"
    assert main(["report", str(data), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err
    assert not out.exists()


@pytest.mark.parametrize("broken, content, expected", [
    ("posterior.nc", "not netCDF", "posterior.nc: not a readable posterior file (OSError"),
    ("summary.csv", "", "summary.csv: not a readable CSV file"),
    ("summary.csv", "parameter,mean\nK_v,4\n", "summary.csv: no column sd, hdi_3%"),
    ("summary.csv", "parameter,mean,sd,hdi_3%,hdi_97%,r_hat,ess_bulk\nK_v,x,1,1,1,1,1\n",
     "summary.csv: column mean holds text"),
    ("no_ratio", "", "posterior.nc: no K_v_over_K_z draws"),
])
def test_report_refuses_a_broken_fit_folder_and_writes_nothing(tmp_path, capsys, broken,
                                                               content, expected):
    """An ``infer`` folder whose posterior or summary is not one: a one-line error
    naming the file, before any figure is written."""
    import arviz as az

    from granular_hammer.data import results
    from granular_hammer.inference import sites

    fit = tmp_path / "fit"
    shutil.copytree(_tiny(tmp_path), fit / results.DATA)
    draws = {sites.RATIO if broken != "no_ratio" else "x": np.full((2, 10), 0.4)}
    az.from_dict(posterior=draws).to_netcdf(str(fit / results.POSTERIOR))
    (fit / results.SUMMARY).write_text("parameter,mean,sd,hdi_3%,hdi_97%,r_hat,ess_bulk\n"
                                       "K_v,4,1,2,6,1.0,500\n")
    if broken != "no_ratio":
        (fit / broken).write_text(content)
    out = tmp_path / "report"
    assert main(["report", str(fit), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0], err
    assert not out.exists()


def test_report_on_virtual_experiments_states_what_they_are_and_the_first_blow(tmp_path):
    """A data folder with a DEM provenance gets a section saying what the data are,
    the bed's checks, and each first blow measured and from the model with the
    paper's K (checked against the diffrax solver, an independent integration)."""
    import json

    exps = replica_experiments()
    exps = exps[exps["experiment_id"].isin(["fig2a_h100", "fig4_dD40"])].reset_index(drop=True)
    data = simulate_dataset(exps, 3.0, 5.0, janssen_length=np.where(
        exps["container_diameter_m"].notna(), 0.25 * exps["container_diameter_m"], np.nan),
        n_impacts=6, seed=1, solver="closed_form")
    folder = write_dataset(data, tmp_path / "dem")
    (folder / "provenance.json").write_text(json.dumps({
        "what": "virtual experiments: discrete-element simulations, not measurements",
        "engine": "LAMMPS 20250722", "material": {"grain_diameter_min_m": 1.8e-3,
                                                  "grain_diameter_max_m": 2.2e-3,
                                                  "normal_stiffness_n_m": 12000.0,
                                                  "restitution": 0.5, "friction": 0.5},
        "beds": {"wide": {"shape": "periodic", "width_m": 0.1}},
        "series": {"fig2a_h100": {"bed": "wide", "blows_done": 6, "status": "running",
                                  "wall_clock_s": [3600.0], "surface_m": 0.1,
                                  "deepest_m": [0.05, 0.06, 0.058]}}}))
    (folder / "checks.json").write_text(json.dumps({
        "repose": {"angle_deg": 15.5, "mu": 0.277},
        "ball_drops": {"0.050": {"drop_height_m": 0.05, "ball_diameter_m": 0.016,
                                 "depth_m": 0.02, "uehara_depth_m": 0.025,
                                 "ratio_dem_to_uehara": 0.8}}}))
    out = tmp_path / "report"
    assert main(["report", str(folder), "--out", str(out)]) == 0
    page = (out / "report.md").read_text()
    section = page[page.index("## Virtual experiments"):page.index("## Caveats")]
    assert "discrete-element simulations** (LAMMPS 20250722)" in section
    assert "| fig2a_h100 | wide | 6 | running | 1.00 |" in section
    # the geometry: box period in impactor diameters (0.1 m / d), bed depth, deepest tip,
    # and tip to floor (0.1 - 0.06 m) in mean grain diameters (2 mm) and in d
    d = float(exps.set_index("experiment_id").loc["fig2a_h100", "impactor_diameter_m"])
    assert (f"| fig2a_h100 | period {0.1 / d:.1f} d | 100.0 | 60.0 | 20 | {0.04 / d:.1f} |"
            in section)
    assert "15.5 degrees (mu = 0.277)" in section and "| 5 | 16 | 20.0 | 25.0 | 0.80 |" in section
    reference = simulate_dataset(exps, gh.paper.ESTIMATES["K_v"], gh.paper.ESTIMATES["K_z"],
                                 janssen_length=np.where(exps["container_diameter_m"].notna(),
                                                         0.25 * exps["container_diameter_m"],
                                                         np.nan),
                                 n_impacts=1, solver="diffrax")
    for row, measured, z1 in zip(exps.itertuples(), data.impacts.query("impact == 1").depth_m,
                                 reference.impacts.depth_m, strict=True):
        first_blows = section[section.index("The first blow"):]
        line = next(x for x in first_blows.splitlines()
                    if x.startswith(f"| {row.experiment_id} |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert float(cells[2]) == pytest.approx(1e3 * (measured - row.initial_depth_m), rel=2e-3)
        assert float(cells[3]) == pytest.approx(1e3 * (z1 - row.initial_depth_m), rel=2e-3)
    # a data set without a DEM provenance has no such section
    plain = write_dataset(data, tmp_path / "plain")
    assert main(["report", str(plain), "--out", str(tmp_path / "r2")]) == 0
    assert "## Virtual experiments" not in (tmp_path / "r2" / "report.md").read_text()
