"""Inference: parameter recovery, log density and its gradient, ArviZ output, CLI."""

from pathlib import Path

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from jax.flatten_util import ravel_pytree
from numpyro.infer import Predictive, init_to_median
from numpyro.infer.util import initialize_model, log_density

from granular_hammer.cli import main
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.schema import Dataset, write_dataset
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.fit import InferenceSettings, infer, run_mcmc
from granular_hammer.inference.model import Priors, bound_model
from granular_hammer.inference.posterior import Diagnostics, diagnose, summarize, to_inference_data
from granular_hammer.inference.problem import prepare
from granular_hammer.inference.settings import model_of as _model_of

TRUE_KV, TRUE_KZ, TRUE_RATIO = 6.0, 15.0, 0.25  # lambda = 0.25 D where confined


def _tiny_dataset(n_impacts=30, seed=1, noise=3e-4):
    table = replica_experiments()
    exps = table[table["experiment_id"].isin(
        ["fig1b", "fig2a_h200", "fig2b_d16", "fig2c_steel", "fig4_dD40"])].reset_index(drop=True)
    lam = np.where(exps["experiment_id"] == "fig4_dD40",
                   TRUE_RATIO * exps["container_diameter_m"], np.nan)
    return simulate_dataset(exps, TRUE_KV, TRUE_KZ, janssen_length=lam, n_impacts=n_impacts,
                            noise_m=noise, seed=seed)


@pytest.fixture(scope="module")
def tiny():
    return _tiny_dataset()


@pytest.fixture(scope="module")
def pooled_fit(tiny):
    settings = InferenceSettings(chains=2, warmup=200, draws=200, hierarchical=False,
                                 progress_bar=False)
    return infer(tiny, settings)


def test_parameter_recovery(pooled_fit):
    idata, table, diagnostics, problem = pooled_fit
    assert problem.confined.tolist() == [False, False, False, False, True]
    truth = {"K_v": TRUE_KV, "K_z": TRUE_KZ, "K_v/K_z": TRUE_KV / TRUE_KZ,
             "lambda/D": TRUE_RATIO}
    for name, value in truth.items():
        lo, hi = table.loc[name, "hdi_3%"], table.loc[name, "hdi_97%"]
        assert lo < value < hi, (name, lo, value, hi)
    assert table.loc["K_v/K_z", "sd"] < 0.05  # far tighter than the paper's +- 0.2
    assert diagnostics.divergences == 0
    assert diagnostics.max_r_hat < 1.05


def test_inference_data_groups_and_coordinates(pooled_fit, tmp_path):
    idata = pooled_fit[0]
    for group in ("posterior", "sample_stats", "posterior_predictive", "log_likelihood",
                  "observed_data"):
        assert group in idata.groups()
    assert list(idata.posterior["K_v_experiment"].coords["experiment"].values)[0] == "fig1b"
    obs = idata.observed_data
    assert set(obs["experiment_id"].values) == {"fig1b", "fig2a_h200", "fig2b_d16",
                                                "fig2c_steel", "fig4_dD40"}
    assert obs["impact"].values.min() == 1 and obs["impact"].values.max() == 30
    assert idata.posterior.attrs["noise"] == "process"
    path = tmp_path / "posterior.nc"
    idata.to_netcdf(str(path))
    back = az.from_netcdf(str(path))
    np.testing.assert_array_equal(back.posterior["K_v"].values, idata.posterior["K_v"].values)
    loo = az.loo(back)
    assert np.isfinite(loo.elpd_loo)


def test_process_noise_log_likelihood_matches_numpyro(pooled_fit):
    idata, _, _, problem = pooled_fit
    settings = InferenceSettings(hierarchical=False, noise="process")
    model, args = _model_of(settings, Priors()), (problem,)
    post = idata.posterior
    params = {name: jnp.asarray(post[name].values[0, 3]) for name in
              ("log_K_v", "log_K_z", "sigma_m", "lambda_over_D", "increment_scatter_signed")}
    _, trace = log_density(model, args, {}, params)
    total = float(trace["depth"]["fn"].log_factor)
    ours = idata.log_likelihood["depth"].values[0, 3]
    assert ours.shape == (int(np.asarray(problem.mask).sum()),)
    np.testing.assert_allclose(ours.sum(), total, rtol=1e-10)


def test_measurement_noise_fit_and_log_likelihood(tiny):
    settings = InferenceSettings(chains=1, warmup=100, draws=100, hierarchical=False,
                                 progress_bar=False, noise="measurement")
    problem = prepare(tiny)
    fit = run_mcmc(problem, settings)
    idata = to_inference_data(fit, problem)
    again = to_inference_data(fit, problem)  # the fit is not consumed by a conversion
    assert idata.posterior.attrs["noise"] == again.posterior.attrs["noise"] == "measurement"
    np.testing.assert_array_equal(idata.log_likelihood["depth"], again.log_likelihood["depth"])
    assert "depth_model" in fit.samples and "depth_model" not in idata.posterior
    table = summarize(idata)
    assert table.loc["K_v", "hdi_3%"] < TRUE_KV < table.loc["K_v", "hdi_97%"]
    model, args = _model_of(settings, Priors()), (problem,)
    params = {name: jnp.asarray(idata.posterior[name].values[0, 0]) for name in
              ("log_K_v", "log_K_z", "sigma_m", "lambda_over_D")}
    _, trace = log_density(model, args, {}, params)
    site = trace["depth"]
    theirs = np.asarray(site["fn"].log_prob(site["value"]))[np.asarray(problem.mask)]
    np.testing.assert_allclose(idata.log_likelihood["depth"].values[0, 0], theirs, rtol=1e-10)


@pytest.mark.parametrize("noise", ["process", "measurement"])
@pytest.mark.parametrize("hierarchical", [True, False])
def test_log_density_and_gradient_finite_over_prior_draws(tiny, hierarchical, noise):
    problem = prepare(tiny)
    settings = InferenceSettings(hierarchical=hierarchical, noise=noise)
    model, args = _model_of(settings, Priors()), (problem,)
    info = initialize_model(jax.random.PRNGKey(0), model, model_args=args)
    flat, unravel = ravel_pytree(info.param_info.z)
    potential = jax.jit(lambda x: info.potential_fn(unravel(x)))
    grad = jax.jit(jax.grad(lambda x: info.potential_fn(unravel(x))))
    prior_model = bound_model(Priors(), "partial" if hierarchical else "complete",
                              noise=noise, observed=False)
    prior = Predictive(prior_model, num_samples=20)(jax.random.PRNGKey(1), problem)
    from numpyro.infer.util import unconstrain_fn

    sites = list(info.param_info.z)
    for k in range(20):
        draw = {s: prior[s][k] for s in sites}
        x = ravel_pytree(unconstrain_fn(model, args, {}, draw))[0]
        value, gradient = potential(x), grad(x)
        assert np.isfinite(value) and np.all(np.isfinite(gradient)), (k, draw)
    # gradient against central finite differences at the last draw
    for i in range(x.size):
        e = jnp.zeros(x.size).at[i].set(1e-6)
        fd = (potential(x + e) - potential(x - e)) / 2e-6
        np.testing.assert_allclose(gradient[i], fd, rtol=1e-4, atol=1e-4 * abs(value) * 1e-3)


def test_diffrax_and_closed_form_likelihoods_agree(tiny):
    problem = prepare(tiny)
    point, values = None, []
    for method in ("closed_form", "diffrax"):
        model = _model_of(InferenceSettings(solver=method, noise="process"), Priors())
        info = initialize_model(jax.random.PRNGKey(0), model, model_args=(problem,),
                                init_strategy=init_to_median())
        flat, unravel = ravel_pytree(info.param_info.z)
        point = flat if point is None else point

        def potential(x, f=info.potential_fn, u=unravel):
            return f(u(x))

        values.append((potential(point), jax.grad(potential)(point)))
    np.testing.assert_allclose(values[0][0], values[1][0], rtol=1e-9)
    np.testing.assert_allclose(values[0][1], values[1][1], rtol=1e-6, atol=1e-6)


@pytest.fixture(scope="module")
def cli_run(tiny, tmp_path_factory):
    """``infer`` through the CLI on the tiny data set (shared by the CLI tests below)."""
    import contextlib
    import io

    root = tmp_path_factory.mktemp("cli")
    data = write_dataset(tiny, root / "data")
    out = root / "out"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["infer", str(data), "--out", str(out), "--chains", "2", "--warmup", "150",
                     "--draws", "150", "--no-hierarchical", "--model", "auto"])
    return code, out, stdout.getvalue() + stderr.getvalue(), root


def test_infer_cli_end_to_end(cli_run):
    code, out, captured, _ = cli_run
    assert code == 0
    for name in ("posterior.nc", "summary.csv", "posterior_predictive.png", "pair.png",
                 "diagnostics.txt", "data/experiments.csv", "data/impacts.csv"):
        assert (out / name).is_file(), name
    summary = pd.read_csv(out / "summary.csv", index_col=0)
    for row in ("K_v", "K_z", "K_v/K_z", "lambda/D", "lambda_m[D=82.5mm]"):
        assert row in summary.index
    for column in ("mean", "sd", "hdi_3%", "hdi_97%", "r_hat", "ess_bulk", "ess_tail"):
        assert column in summary.columns
    idata = az.from_netcdf(str(out / "posterior.nc"))
    assert {"posterior", "sample_stats", "posterior_predictive", "log_likelihood",
            "observed_data"} <= set(idata.groups())
    assert "model auto: confined law for 1 experiment(s)" in captured
    assert "diagnostics:" in captured and "verdict:" in captured
    # off a terminal, progress is a few plain lines, not escape codes
    progress = [line for line in captured.splitlines() if line.strip().startswith("NUTS")]
    assert 5 <= len(progress) <= 12, progress
    assert "\x1b[" not in captured and "\r" not in captured


def test_report_from_infer_output_adds_the_posterior(cli_run, capsys):
    _, out, _, root = cli_run
    report = root / "report"
    assert main(["report", str(out), "--out", str(report)]) == 0
    page = (report / "report.md").read_text()
    assert (report / "ratio.png").is_file() and (report / "phenomenology.csv").is_file()
    assert "## 5. The ODE model's posterior" in page and "| K_v/K_z |" in page
    assert "report on the data set and posterior" in capsys.readouterr().out
    # the residual structure, from the fit's own posterior predictive
    residuals = pd.read_csv(report / "residuals.csv")
    idata = az.from_netcdf(str(out / "posterior.nc"))
    draws = idata.posterior_predictive["depth"].stack(s=("chain", "draw")).values
    np.testing.assert_allclose(residuals["residual_m"],
                               idata.observed_data["depth"].values - np.median(draws, axis=1),
                               rtol=1e-5, atol=1e-9)
    assert "Residuals against the posterior predictive" in page
    for exp_id in residuals["experiment_id"].unique():
        assert f"| {exp_id} | " in page[page.index("Residuals against"):]


def test_residual_summary_by_hand():
    """Two series of four blows; the predictive draws are the data shifted by -1 mm
    in the first series (its residual is +1 mm, outside a band 0.4 mm wide) and by 0
    in the second, where one depth is moved out of the band by hand."""
    from granular_hammer.inference.posterior import predictive_residuals, residual_summary

    depth = np.array([0.010, 0.012, 0.013, 0.014, 0.020, 0.021, 0.022, 0.023])
    spread = np.linspace(-2e-4, 2e-4, 101)
    shift = np.r_[np.full(4, -1e-3), np.zeros(4)]
    draws = (depth + shift)[None, :, None] + spread[None, None, :]  # chain, obs, draw
    observed = depth.copy()
    observed[7] += 5e-4
    idata = az.from_dict(
        posterior_predictive={"depth": np.moveaxis(draws, 2, 1)},
        observed_data={"depth": observed},
        coords={"observation": np.arange(8)}, dims={"depth": ["observation"]})
    idata.observed_data = idata.observed_data.assign_coords(
        experiment_id=("observation", ["a"] * 4 + ["b"] * 4),
        impact=("observation", [1, 2, 3, 4] * 2))
    table = predictive_residuals(idata)
    np.testing.assert_allclose(table["residual_m"], -shift + (observed - depth), atol=1e-12)
    assert list(table["inside"]) == [False] * 4 + [True, True, True, False]
    summary = residual_summary(table).set_index("experiment_id")
    assert summary.loc["a", "first_half_mean_m"] == pytest.approx(1e-3)
    assert summary.loc["a", "second_half_mean_m"] == pytest.approx(1e-3)
    assert summary.loc["b", "first_half_mean_m"] == pytest.approx(0.0, abs=1e-12)
    assert summary.loc["b", "second_half_mean_m"] == pytest.approx(2.5e-4)
    assert summary.loc["b", "largest_abs_m"] == pytest.approx(5e-4)
    assert list(summary["inside_fraction"]) == [0.0, 0.75]


PLANNED = ["--impactor-diameter-m", "0.033", "--impactor-mass-kg", "0.21", "--hammer-mass-kg",
           "0.209", "--bulk-density-kg-m3", "1550", "--target-depth-m", "0.09"]


def strict_json(path):
    """Parse a JSON file as a strict parser does: Infinity and NaN are refused."""
    import json

    def refuse(constant):
        raise ValueError(f"{path}: {constant} is not JSON")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


def test_plan_cli_answers_both_questions_and_moves_the_right_way(cli_run, capsys):
    _, out, _, root = cli_run
    medians = {}
    for h in ("0.1", "0.4"):
        plan = root / f"plan_h{h}"
        assert main(["plan", str(out), *PLANNED, "--drop-height-m", h, "--draws", "200",
                     "--out", str(plan)]) == 0
        result = strict_json(plan / "plan.json")
        assert result["setup"]["container_diameter"] is None  # unbounded bed
        assert result["hdi_3%"] <= result["median"] <= result["hdi_97%"]
        assert (plan / "plan.png").is_file()
        medians[h] = result["median"]
    assert medians["0.4"] < medians["0.1"]  # a higher drop needs fewer blows
    n_blows = int(medians["0.1"])
    plan = root / "plan_height"
    assert main(["plan", str(out), *PLANNED, "--impacts", str(n_blows), "--draws", "200",
                 "--out", str(plan)]) == 0
    height = strict_json(plan / "plan.json")
    # the drop height that reaches 90 mm in the blows a 10 cm drop needs is about 10 cm
    assert 0.08 < height["median"] < 0.125, height
    assert "94% interval" in capsys.readouterr().out


def test_every_json_the_package_ships_or_writes_is_strict(tmp_path):
    from granular_hammer.data.schema import write_json
    from granular_hammer.data.shipped import shipped_data_dir

    for path in Path(shipped_data_dir()).rglob("*.json"):
        strict_json(path)
    written = strict_json(write_json(tmp_path / "x.json", {
        "inf": float("inf"), "nan": np.nan, "n": np.int64(3), "v": [np.float64(0.5)]}))
    assert written == {"inf": None, "nan": None, "n": 3, "v": [0.5]}


def test_plan_cli_refuses_bad_requests(cli_run, capsys):
    _, out, _, root = cli_run
    assert main(["plan", str(out), *PLANNED[:-2], "--target-depth-m", "0.01",
                 "--drop-height-m", "0.2", "--out", str(root / "p1")]) == 2
    assert "deeper than --initial-depth-m" in capsys.readouterr().err
    assert main(["plan", str(root / "nowhere"), *PLANNED, "--drop-height-m", "0.2",
                 "--out", str(root / "p2")]) == 2
    assert "posterior.nc: not found" in capsys.readouterr().err
    assert not (root / "p1").exists() and not (root / "p2").exists()


def test_infer_cli_refuses_bad_data_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "experiments.csv").write_text("experiment_id,impactor_diameter_m\na,0.05\n")
    out = tmp_path / "out"
    assert main(["infer", str(bad), "--out", str(out)]) == 2
    assert "column impactor_mass_kg" in capsys.readouterr().err
    assert not out.exists()


def test_model_confined_requires_walls(tmp_path):
    table = replica_experiments().iloc[:2].reset_index(drop=True)
    dataset = simulate_dataset(table, 6.0, 15.0, n_impacts=5)
    with pytest.raises(ValueError, match="container"):
        prepare(dataset, "confined")


def test_verdict_says_why_with_one_chain():
    one_chain = Diagnostics(float("nan"), 500.0, 500.0, 0, 1000)
    assert not one_chain.ok
    assert "one" in one_chain.verdict() and "chains disagree" not in one_chain.verdict()
    disagree = Diagnostics(1.2, 500.0, 500.0, 0, 1000).verdict()
    assert "chains disagree" in disagree
    assert Diagnostics(1.001, 500.0, 500.0, 0, 1000).ok


def test_a_parameter_piled_against_its_prior_s_bound_is_not_ok():
    """The DEM campaign's power-law n piled at 3.97 +- 0.03 against the first
    prior's bound 4: that is flagged, in the verdict and in compare's "fits not to
    trust"; the same posterior well inside a wider bound, and the prior's own draws,
    are not."""
    import xarray as xr
    from scipy.stats import truncnorm

    from granular_hammer.inference.posterior import at_prior_bounds
    from granular_hammer.viz.comparison import doubtful_fits as _doubtful_fits

    rng = np.random.default_rng(0)
    piled = np.minimum(rng.normal(3.97, 0.03, (2, 500)), 4.0)
    posterior = xr.Dataset({"n": (("chain", "draw"), piled)})
    said = at_prior_bounds(posterior, {"n": (1.0, 4.0)})
    assert len(said) == 1 and "upper bound 4" in said[0], said
    assert at_prior_bounds(posterior, Priors().hard_bounds()) == ()  # [1, 8]
    low = xr.Dataset({"n": (("chain", "draw"), np.maximum(rng.normal(1.03, 0.03, (2, 500)), 1.0))})
    assert "lower bound 1" in at_prior_bounds(low, Priors().hard_bounds())[0]
    _, loc, scale, a, b = Priors().law_prior("n")
    prior = truncnorm((a - loc) / scale, (b - loc) / scale, loc, scale).rvs(
        (2, 2000), random_state=1)
    assert at_prior_bounds(xr.Dataset({"n": (("chain", "draw"), prior)}),
                           Priors().hard_bounds()) == ()
    diagnostics = Diagnostics(1.001, 500.0, 500.0, 0, 1000, at_bound=said)
    assert not diagnostics.ok
    assert "piles against its prior's upper bound 4" in diagnostics.verdict()
    totals = pd.DataFrame([{"model": "power", "max_r_hat": 1.0, "divergences": 0,
                            "at_prior_bound": said[0], "lfo_at_prior_bound": ""}])
    doubts = _doubtful_fits(totals)
    assert len(doubts) == 1 and "upper bound 4" in doubts[0], doubts


def test_draws_that_are_not_numbers_fail_the_verdict():
    """A run whose draws are NaN (a sampler that never left an invalid point) is
    FAILED, not "R-hat undefined: run more chains" as its NaN R-hat once read."""
    import arviz as az

    from granular_hammer.inference import sites
    from granular_hammer.inference.posterior import diagnose

    nan = np.full((2, 50), np.nan)
    idata = az.from_dict(posterior={sites.K_V: nan, sites.K_Z: nan},
                         sample_stats={"diverging": np.ones((2, 50), dtype=bool)})
    table = az.summary(idata, round_to="none")
    diagnostics = diagnose(idata, table)
    assert diagnostics.non_finite == 100 and diagnostics.failed and not diagnostics.ok
    verdict = diagnostics.verdict()
    assert "verdict: FAILED - 100 of 100 draws are not numbers" in verdict
    assert "one" not in verdict.split("FAILED")[1].split(";")[0]


def test_same_shapes_with_other_ids_compile_nothing_new(tiny):
    """The experiment ids, the model's name and the notes are labels, not part of the
    compiled programs: a second campaign of the same shapes with other ids reuses
    every compiled program (lowerings counted with jax.monitoring)."""
    settings = InferenceSettings(chains=1, warmup=30, draws=30, hierarchical=True,
                                 progress_bar=False)
    infer(tiny, settings)
    renamed = Dataset(tiny.experiments.assign(experiment_id=lambda t: "new_" + t.experiment_id),
                      tiny.impacts.assign(experiment_id=lambda t: "new_" + t.experiment_id))
    lowerings = []

    def listen(event, duration, **_):
        if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            lowerings.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        idata, _, _, problem = infer(renamed, settings)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert problem.experiment_ids[0].startswith("new_")
    assert list(idata.posterior["K_v_experiment"].coords["experiment"].values) == list(
        problem.experiment_ids)
    assert lowerings == [], f"{len(lowerings)} programs compiled again"


def test_command_line_sampler_defaults_are_the_settings_defaults():
    """``infer``'s flags default to :class:`InferenceSettings` (the README and the
    benchmarks quote those)."""
    from granular_hammer import cli

    args = cli.build_parser().parse_args(["infer", "data/replica", "--out", "unused"])
    settings = cli.common.settings(args)
    for name in ("chains", "warmup", "draws", "seed", "hierarchy", "chain_method",
                 "target_accept", "retry_target_accept"):
        assert getattr(settings, name) == getattr(InferenceSettings(), name), name


def test_a_divergent_fit_is_sampled_again_at_the_retry_target(tiny, monkeypatch):
    """Divergences at ``target_accept`` (here one, marked on the real first run's
    draws) send the fit through NUTS once more at ``retry_target_accept``; its draws
    are the fit's, and a note says so. A clean run, or no retry target, samples once."""
    from granular_hammer.inference import sampling

    real, targets = sampling.run_nuts, []

    def first_run_diverges(*args, **kwargs):
        config = args[4]
        targets.append(config.target_accept)
        draws = real(*args, **kwargs)
        if len(targets) == 1:
            diverging = np.array(draws.diverging, copy=True)
            diverging[0, 0] = True
            draws = draws._replace(diverging=diverging)
        return draws

    monkeypatch.setattr(sampling, "run_nuts", first_run_diverges)
    problem = prepare(tiny)
    settings = InferenceSettings(chains=1, warmup=60, draws=60, hierarchical=False,
                                 progress_bar=False)
    fit = run_mcmc(problem, settings)
    assert targets == [0.9, 0.95]
    assert not fit.stats["diverging"].any()  # the second run's draws
    idata = to_inference_data(fit, problem)  # the diagnostics read what the draws record
    diagnostics = diagnose(idata, summarize(idata))
    assert (diagnostics.target_accept, diagnostics.divergences_before_retry) == (0.95, 1)
    assert ("1 of 60 draws divergent at target_accept 0.9: sampled again from the same start "
            "at target_accept 0.95, 0 of 60 divergent; the fit is the second run") in fit.notes
    targets.clear()
    fit = run_mcmc(problem, InferenceSettings(chains=1, warmup=60, draws=60, hierarchical=False,
                                              progress_bar=False, retry_target_accept=None))
    assert targets == [0.9] and fit.stats["diverging"].sum() == 1
    assert (fit.target_accept, fit.divergences_before_retry) == (0.9, 0)
    assert not any("sampled again" in note for note in fit.notes)


def test_pointwise_draws_predictive_computes_the_kept_draws_only(tiny, monkeypatch):
    """``pointwise_draws="predictive"`` (infer's command line) evaluates the filter and
    the simulated campaign at the predictive's draws only: the same log-likelihood
    there as the conversion at every draw, the posterior untouched."""
    from granular_hammer.inference import posterior

    problem = prepare(tiny)
    fit = run_mcmc(problem, InferenceSettings(chains=1, warmup=60, draws=60,
                                              hierarchical=False, progress_bar=False))
    monkeypatch.setattr(posterior, "predictive_thinning", lambda chains, draws: 3)
    every = to_inference_data(fit, problem)
    kept = to_inference_data(fit, problem, pointwise_draws="predictive")
    draws = np.arange(0, 60, 3)
    assert every.log_likelihood.sizes["draw"] == 60 and kept.posterior.sizes["draw"] == 60
    for idata in (every, kept):
        np.testing.assert_array_equal(idata.posterior_predictive["draw"].values, draws)
    np.testing.assert_array_equal(kept.log_likelihood["draw"].values, draws)
    np.testing.assert_allclose(kept.log_likelihood["depth"].values,
                               every.log_likelihood["depth"].values[:, draws], rtol=1e-10)
    assert np.all(np.isfinite(kept.posterior_predictive["depth"].values))
    with pytest.raises(ValueError, match="pointwise_draws"):
        to_inference_data(fit, problem, pointwise_draws="some")


def test_posterior_nc_keeps_every_posterior_draw_and_about_1000_of_the_rest(tmp_path):
    """The predictive keeps every k-th draw of each chain (k the smallest with at most
    PREDICTIVE_DRAWS in all), the draw coordinate naming them; the written file keeps
    the log-likelihood of those draws and every draw of the posterior."""
    from granular_hammer.data.results import stored_draws
    from granular_hammer.inference.posterior import PREDICTIVE_DRAWS, predictive_thinning

    assert predictive_thinning(4, 1000) == 4 and predictive_thinning(2, 150) == 1
    assert predictive_thinning(4, 1001) == 5 and 4 * 1001 / 5 <= PREDICTIVE_DRAWS
    rng = np.random.default_rng(0)
    kept = np.arange(0, 1000, 4)
    idata = az.from_dict(posterior={"K_v": rng.normal(size=(4, 1000))},
                         log_likelihood={"depth": rng.normal(size=(4, 1000, 3))})
    idata.add_groups(posterior_predictive=az.from_dict(
        posterior={"depth": rng.normal(size=(4, 250, 3))}).posterior.assign_coords(draw=kept))
    stored = stored_draws(idata)
    assert stored.posterior.sizes["draw"] == 1000
    np.testing.assert_array_equal(stored.log_likelihood["draw"].values, kept)
    np.testing.assert_array_equal(stored.log_likelihood["depth"].values,
                                  idata.log_likelihood["depth"].values[:, kept])
    assert idata.log_likelihood.sizes["draw"] == 1000  # the fit in memory keeps them all
    stored.to_netcdf(str(tmp_path / "p.nc"))
    assert az.from_netcdf(str(tmp_path / "p.nc")).log_likelihood.sizes["draw"] == 250


def test_write_netcdf_reads_back_as_written_one_chunk_per_variable(tmp_path):
    """posterior.nc as ArviZ's own writer lays it out (``az.from_netcdf`` gives back
    every group, identical), each variable stored in one chunk."""
    import h5py

    from granular_hammer.data.results import write_netcdf

    rng = np.random.default_rng(1)
    idata = az.from_dict(posterior={"K_v": rng.normal(size=(2, 50)),
                                    "K_v_e": rng.normal(size=(2, 50, 3))},
                         log_likelihood={"depth": rng.normal(size=(2, 50, 7))},
                         observed_data={"depth": rng.normal(size=7)},
                         coords={"experiment": ["a", "b", "c"]},
                         dims={"K_v_e": ["experiment"]})
    idata.posterior.attrs["model"] = "auto"
    path = write_netcdf(idata, tmp_path / "p.nc")
    again = az.from_netcdf(str(path))
    assert set(again.groups()) == set(idata.groups())
    for group in idata.groups():
        assert getattr(again, group).identical(getattr(idata, group)), group
    with h5py.File(path) as f:
        for name, shape in (("posterior/K_v_e", (2, 50, 3)), ("log_likelihood/depth", (2, 50, 7))):
            assert f[name].chunks in (None, shape) and f[name].compression is None
