"""``--kz-population per-law``: the experiments under the Janssen-like law scatter
around their own population K_z (their K_z multiplies lambda^2 exp(z/lambda), the
open beds' z^2). The model gives each experiment its population's mean, a campaign
whose tubes have another K_z is recovered by it (and the shared population has to
widen its spread instead), and plan and design draw a tube's new preparation from
the tubes' population."""

import re
from dataclasses import replace

import numpy as np
import numpyro
import pytest

from granular_hammer.analysis import design
from granular_hammer.analysis.plan import Setup, posterior_worlds
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference import sites
from granular_hammer.inference.fit import InferenceSettings, choose_parameterisation, infer
from granular_hammer.inference.hierarchy import no_pooling as _no_pooling
from granular_hammer.inference.model import bound_model
from granular_hammer.inference.problem import prepare

KV, KZ_OPEN, KZ_TUBE, LAMBDA_OVER_D = 6.0, 15.0, 3.0, 0.4
OPEN = ["fig2a_h100", "fig2a_h400", "fig2b_d16", "fig2b_d50"]
TUBES = ["fig4_dD30", "fig4_dD40"]
# warmup 400: after 200 the per-law fit's tau_K_z (near its funnel at 0) had R-hat
# 1.08, ESS 23 and a divergence on an AVX2 machine (AMD EPYC) while it was clean on
# the earlier sessions' machine: their BLAS differ in the last bits; after 400, R-hat 1.01
SETTINGS = InferenceSettings(chains=2, warmup=400, draws=300, chain_method="vectorized",
                             progress_bar=False, seed=1)


def _table():
    table = replica_experiments()
    return table[table["experiment_id"].isin(OPEN + TUBES)].reset_index(drop=True)


def _campaign(seed=2):
    table = _table()
    tube = table["experiment_id"].isin(TUBES).to_numpy()
    kz = np.where(tube, KZ_TUBE, KZ_OPEN)
    lam = np.where(tube, LAMBDA_OVER_D * table["container_diameter_m"].to_numpy(), np.nan)
    return simulate_dataset(table, KV, kz, janssen_length=lam, n_impacts=40, noise_m=2e-4,
                            increment_scatter=0.03, seed=seed, solver="closed_form")


def _experiment_kz(problem, population, values):
    model = bound_model(pooling="complete", friction_population=population)
    with numpyro.handlers.seed(rng_seed=0), numpyro.handlers.substitute(data=values):
        trace = numpyro.handlers.trace(model).get_trace(problem, likelihood=False)
    return trace, np.asarray(trace[sites.K_Z_EXPERIMENT]["value"])


def test_each_experiment_gets_its_population_s_mean():
    data = _campaign()
    problem = prepare(data, "auto")
    tube = np.asarray(problem.confined)
    assert tube.sum() == 2
    values = {sites.LOG_K_Z: np.log(15.0), sites.LOG_K_Z_JANSSEN: np.log(3.0)}
    trace, kz = _experiment_kz(problem, "per-law", values)
    np.testing.assert_allclose(kz, np.where(tube, 3.0, 15.0), rtol=1e-12)
    trace, kz = _experiment_kz(problem, "shared", values)
    assert sites.LOG_K_Z_JANSSEN not in trace
    np.testing.assert_allclose(kz, 15.0, rtol=1e-12)
    # no Janssen-law experiment (the unbounded model): nothing to split, the same model
    trace, _ = _experiment_kz(prepare(data, "unbounded"), "per-law", values)
    assert sites.LOG_K_Z_JANSSEN not in trace
    with pytest.raises(ValueError, match="friction_population"):
        _experiment_kz(problem, "per-tube", values)
    # the classic hierarchy (no data centring): each experiment's log K_z is drawn
    # around its population's mean
    assert problem.centre is None
    model = bound_model(pooling="partial", friction_population="per-law")
    with numpyro.handlers.seed(rng_seed=0), numpyro.handlers.substitute(data=values):
        trace = numpyro.handlers.trace(model).get_trace(problem, likelihood=False)
    loc = np.asarray(trace[sites.LOG_K_Z_EXPERIMENT]["fn"].loc)
    np.testing.assert_allclose(loc, np.log(np.where(tube, 3.0, 15.0)), rtol=1e-12)


@pytest.fixture(scope="module")
def fits():
    data = _campaign()
    return data, infer(data, replace(SETTINGS, friction_population="per-law"))


def _inside(table, name, value):
    return table.loc[name, "hdi_3%"] <= value <= table.loc[name, "hdi_97%"]


def test_tubes_with_their_own_friction_are_recovered_per_law(fits):
    data, (idata, table, diagnostics, problem) = fits
    assert idata.posterior.attrs["friction_population"] == "per-law"
    assert _inside(table, "K_z", KZ_OPEN), table.loc[["K_z"]]
    assert _inside(table, "K_z_janssen", KZ_TUBE), table.loc[["K_z_janssen"]]
    assert _inside(table, "lambda/D", LAMBDA_OVER_D), table.loc[["lambda/D"]]
    # Few divergences, not none: over the seeds 1, 11, 12, 13 (2026-12-17, AMD EPYC)
    # this fit had 0, 13, 0, 0 of 600, the divergent draws at small increment_scatter
    # and large sigma_m (the noise model's funnel, quantiles 0.20 and 0.90 of their
    # posteriors), not in the populations' K_z
    assert diagnostics.divergences <= 0.05 * diagnostics.n_samples, diagnostics
    # the preparations do not differ within a population: the spread is small
    assert table.loc["tau_K_z", "mean"] < 0.05, table.loc[["tau_K_z"]]
    # the parameterisation's note measures the spread around each population's mean;
    # around one shared mean the no-pooling fits differ by the factor 5 (log 5 = 1.6
    # between the groups: 0.8 as an sd over the six series)
    note = next(n for n in problem.notes if n.startswith("hierarchy:"))
    assert float(re.search(r"own error ([0-9.e+-]+)", note).group(1)) < 0.05, note
    centred, _ = _no_pooling(prepare(data, "auto"), SETTINGS)
    confined = np.asarray(centred.confined)
    shared = choose_parameterisation(centred)[1]
    assert float(re.search(r"own error ([0-9.e+-]+)", shared).group(1)) > 0.5, shared
    per_law = choose_parameterisation(centred, groups=confined)[1]
    assert float(re.search(r"own error ([0-9.e+-]+)", per_law).group(1)) < 0.05, per_law


def test_plan_and_design_draw_a_tube_from_the_tubes_population(fits):
    data, (idata, _, _, _) = fits
    row = data.experiments.set_index("experiment_id").loc["fig4_dD40"]
    setup = Setup.from_row(row)
    tube = posterior_worlds(idata.posterior, setup, 400)
    assert tube.confined
    assert 0.6 * KZ_TUBE < np.median(tube.friction) < 1.6 * KZ_TUBE
    open_setup = replace(setup, container_diameter=float("inf"))
    open_bed = posterior_worlds(idata.posterior, open_setup, 400)
    assert 0.6 * KZ_OPEN < np.median(open_bed.friction) < 1.6 * KZ_OPEN
    # design: a tube's series is what informs K_z_janssen
    candidates = design.default_candidates(data, n_impacts=20, points=3)
    ranked = design.expected_information(idata.posterior, candidates, "K_z_janssen",
                                         n_draws=4)
    confined = ranked["law"] == "janssen"
    assert confined.any() and (~confined).any()
    # an open bed informs K_z_janssen only through K_v (shared) and the posterior's
    # correlations; a tube's series measures it (0.43 against 0.09 nats, measured)
    top = ranked.sort_values("rank")
    assert (top["law"].iloc[:3] == "janssen").all(), top
    gain = ranked.groupby(confined)["eig_nats"].max()
    assert gain[True] > 3 * gain[False], gain
    with pytest.raises(ValueError, match="K_z_janssen"):
        design.expected_information(idata.posterior.drop_vars(sites.K_Z_JANSSEN), candidates,
                                    "K_z_janssen", n_draws=4)


def test_report_names_both_populations(fits, tmp_path):
    from granular_hammer.cli import main
    from granular_hammer.data import results

    data, (idata, table, diagnostics, _) = fits
    out = results.write_fit(tmp_path / "fit", data, idata, table, diagnostics.verdict())
    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    text = (tmp_path / "report" / "report.md").read_text()
    line = next(t for t in text.splitlines() if "own population" in t)
    kz_j = table.loc["K_z_janssen", "mean"]
    assert f"K_z_janssen = {kz_j:.3g}" in line, line
