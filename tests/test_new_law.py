"""A friction law with a parameter of its own, defined here and not in the package, runs
through the whole chain: simulate, infer, compare, plan and design (issue 39.1).

The law: ``F = K_z rho g d (z + c d)^2``, a lateral law whose friction already acts at
the surface (a crust, or a bed loaded from above), with ``c >= 0`` (``c = 0``: the
paper's law). Its closed form is the lateral law's in ``z + c d``, so the closed form
written below is checked against diffrax (an independent solver of the same force).
"""

import jax.numpy as jnp
import numpy as np
import pytest

import granular_hammer as gh
from granular_hammer.analysis import design
from granular_hammer.analysis.plan import Setup, impacts_to_reach, posterior_worlds
from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference.compare import compare_models
from granular_hammer.inference.fit import InferenceSettings, infer
from granular_hammer.law_table import (
    LATERAL,
    FrictionLaw,
    LawParameter,
    law_named,
    register_law,
    unregister_law,
)
from granular_hammer.physics import laws

KV, KZ, C = 6.0, 15.0, 0.6
OFFSET = LawParameter("c", 0.0, ("half-normal", 1.0), bounds=(0.0, np.inf), option="offset",
                      description="offset c of the friction (z + c d)^2, in impactor diameters")


def _shape(z, lam, p, d):
    return (z + p["c"] * d) ** 2


def _particular(z, b, a, lam, p, d):
    return LATERAL.particular(z + p["c"] * d, b, a, lam, p, d)


def _friction_only(start, work, lam, p, d):
    # ((z + c d)^3 - (z0 + c d)^3) / 3 = work
    shift = p["c"] * d
    return jnp.cbrt((start + shift) ** 3 + 3.0 * work) - shift


OFFSET_LAW = FrictionLaw("lateral+offset", _shape, _particular, _friction_only,
                         parameters=(OFFSET,),
                         description="K_z rho g d (z + c d)^2: friction from the surface on")
SETTINGS = InferenceSettings(chains=2, warmup=150, draws=200, hierarchical=False,
                             chain_method="vectorized", progress_bar=False, seed=2,
                             law=OFFSET_LAW.name)


@pytest.fixture(scope="module")
def registered():
    law = register_law(OFFSET_LAW)
    yield law
    unregister_law(law.name)
    gh.clear_caches()


def _table():
    table = replica_experiments()
    open_beds = table[table["container_diameter_m"].isna()]
    return open_beds[open_beds["experiment_id"].isin(
        ["fig2a_h100", "fig2a_h400", "fig2b_d16", "fig2b_d50"])].reset_index(drop=True)


@pytest.fixture(scope="module")
def data(registered):
    return simulate_dataset(_table(), KV, KZ, n_impacts=30, noise_m=2e-4,
                            increment_scatter=0.03, seed=4, solver="closed_form",
                            law=OFFSET_LAW.name, law_parameters={"c": C})


@pytest.fixture(scope="module")
def fitted(data):
    return infer(data, SETTINGS)


def test_the_table_takes_the_law_and_derives_its_site_prior_and_neutral_value(registered):
    from granular_hammer.inference import sites
    from granular_hammer.inference.model import Priors

    assert law_named("lateral+offset") is registered and registered.index == len(laws.LAWS) - 1
    assert "c" in laws.PARAMETERS and "c" in sites.summary_head()
    assert Priors().law_prior("c") == ("half-normal", 1.0)
    assert gh.Prefactors(KV, KZ, c=0.3).parameter("c") == 0.3
    assert gh.Prefactors(KV, KZ).parameter("c") == 0.0
    with pytest.raises(ValueError, match="must be >= 0"):
        gh.Prefactors(KV, KZ, c=-0.1)
    with pytest.raises(ValueError, match="already registered"):
        register_law(OFFSET_LAW)


def test_its_closed_form_matches_diffrax_and_is_lateral_at_c_0(registered):
    """Closed form against an adaptive diffrax solve of the same force (rtol 1e-11),
    both for the new law; at c = 0 the law is the paper's, bit for bit."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(KV, KZ, c=C)
    exact = gh.closed_form_series(experiment, prefactors, 40, registered.index)
    ode = gh.impact_series(experiment, prefactors, 40, registered.index,
                           gh.SolverOptions(adaptive=True, rtol=1e-11, atol=1e-13))
    np.testing.assert_allclose(exact.depth, ode.depth, rtol=1e-8)
    lateral = gh.closed_form_series(experiment, gh.Prefactors(KV, KZ), 40, LATERAL.index)
    at_zero = gh.closed_form_series(experiment, gh.Prefactors(KV, KZ, c=0.0), 40,
                                    registered.index)
    np.testing.assert_array_equal(at_zero.depth, lateral.depth)
    # the friction from the surface on: every blow goes less deep than the paper's
    assert bool(jnp.all(exact.depth < lateral.depth))


def test_infer_recovers_its_parameter(fitted):
    idata, summary, diagnostics, problem = fitted
    assert problem.law_parameters == ("c",)
    assert "c" in idata.posterior and "c_signed" in idata.posterior
    assert summary.loc["c", "hdi_3%"] <= C <= summary.loc["c", "hdi_97%"], summary.loc[["c"]]
    assert summary.loc["K_z", "hdi_3%"] <= KZ <= summary.loc["K_z", "hdi_97%"]
    assert diagnostics.divergences == 0


def test_compare_ranks_it_against_the_paper_s_law_and_reports_its_parameter(data):
    _, totals, _ = compare_models(data, SETTINGS, models=("lateral", OFFSET_LAW.name),
                                  fraction=0.5, leave_future_out=False)
    row = totals.set_index("model").loc[OFFSET_LAW.name]
    assert row["law_parameter"] == "c"
    assert row["law_parameter_hdi_3%"] <= C <= row["law_parameter_hdi_97%"]
    elpd = totals.set_index("model")["elpd_loo"]
    assert elpd[OFFSET_LAW.name] > elpd["lateral"], totals


def test_plan_draws_its_parameter_and_a_crust_takes_more_blows(fitted):
    idata = fitted[0]
    setup = Setup(0.033, 0.21, 0.209, 0.255, 1550.0)
    worlds = posterior_worlds(idata.posterior, setup, n_draws=30)
    assert worlds.open_law == OFFSET_LAW.name and worlds.law_parameters["c"].shape == (30,)
    without = posterior_worlds(idata.posterior, setup, n_draws=30)
    without.law_parameters = {"c": np.zeros(30)}
    crust = impacts_to_reach(setup, worlds, 0.12, max_impacts=400)
    bare = impacts_to_reach(setup, without, 0.12, max_impacts=400)
    assert np.all(crust > bare)


def test_design_ranks_candidates_under_it(fitted, data):
    idata = fitted[0]
    candidates = design.default_candidates(data, n_impacts=20, points=3, confined=False)
    ranked = design.expected_information(idata.posterior, candidates, "K_v/K_z", n_draws=8)
    assert set(ranked["law"]) == {OFFSET_LAW.name}
    assert np.isfinite(ranked["eig_nats"]).all() and (ranked["eig_nats"] > 0).all()
    # named, not positional: the K_z target reads the K_z column whatever the order
    by_kz = design.expected_information(idata.posterior, candidates, "K_z", n_draws=8)
    assert (by_kz["sd_after_K_z"] < ranked.attrs["sd_before"]["K_z"]).all()


def test_only_a_registered_law_can_be_removed(registered):
    """A user's law goes again (the fixture removes this one); the package's stay."""
    with pytest.raises(ValueError, match="stays"):
        unregister_law("lateral")
    with pytest.raises(ValueError, match="no friction law"):
        unregister_law("no-such-law")
