"""The hierarchy's data-centred parameterisation: an exact change of variables (the
model is the same whatever the centring constants), the centring constants from one
series at a time, and the sampler's geometry on clean data (no preparation or
impact-to-impact scatter), where the spreads go to zero."""

from dataclasses import replace

import numpy as np
import numpyro
import pytest
from numpyro import handlers
from scipy.stats import multivariate_normal, norm

from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference import sites
from granular_hammer.inference.fit import InferenceSettings, infer, series_centres
from granular_hammer.inference.hierarchy import no_pooling
from granular_hammer.inference.mode import laplace_start
from granular_hammer.inference.model import Priors, _data_centred
from granular_hammer.inference.potential import CONSTRAIN_BLOCK, constrained, potential
from granular_hammer.inference.problem import prepare
from granular_hammer.inference.settings import model_of
from granular_hammer.inference.start import init_to_prior_bulk


def _forward(u, mu, tau, centre, precision):
    """x(u) and log p(u) as the model computes them."""
    with handlers.trace() as trace, handlers.substitute(data={"u": u}):
        with numpyro.plate("experiment", u.shape[0]):
            x = _data_centred("u", mu, tau, centre, precision)
    return np.asarray(x), float(np.sum(trace["u"]["fn"].log_prob(u)))


def _inverse(x, mu, tau, centre, precision):
    """u(x) and log|det dx/du|, written independently with numpy (posterior of a
    normal prior times a normal likelihood)."""
    d = np.diag(tau)
    us, log_det = [], 0.0
    for xe, ce, pe in zip(x, centre, precision, strict=True):
        m = np.eye(2) + d @ pe @ d
        cov = d @ np.linalg.inv(m) @ d
        mean = mu + cov @ pe @ (ce - mu)
        factor = d @ np.linalg.cholesky(np.linalg.inv(m))
        us.append(np.linalg.solve(factor, xe - mean))
        log_det += np.log(abs(np.linalg.det(factor)))
    return np.array(us), log_det


@pytest.mark.parametrize("tau", [(0.3, 0.2), (-0.05, 1e-3), (1e-7, -2e-6), (2.0, 0.9)])
@pytest.mark.parametrize("centred", [True, False])
def test_change_of_variables_is_exact(tau, centred):
    rng = np.random.default_rng(7)
    n = 5
    mu = np.array([1.5, 2.4])
    tau = np.asarray(tau)
    if centred:
        centre = mu + rng.normal(0, 0.2, (n, 2))
        a = rng.normal(size=(n, 2, 2))
        precision = np.einsum("eij,ekj->eik", a, a) * 1e4 + 10 * np.eye(2)
    else:
        centre, precision = np.zeros((n, 2)), np.zeros((n, 2, 2))
    x = mu + np.abs(tau) * rng.normal(size=(n, 2))
    u, log_det = _inverse(x, mu, tau, centre, precision)
    x_back, log_p_u = _forward(u, mu, tuple(tau), centre, precision)
    np.testing.assert_allclose(x_back, x, rtol=0, atol=1e-9 * np.abs(tau).max())
    log_p_x = np.sum(norm.logpdf(x, mu, np.abs(tau)))
    # p(u) = p(x(u)) |det dx/du|: the same model whatever the centring
    np.testing.assert_allclose(log_p_u, log_p_x + log_det, rtol=1e-10)
    if not centred:  # zero precision is the plain non-centred form
        np.testing.assert_allclose(u, (x - mu) / tau, rtol=1e-10)
        np.testing.assert_allclose(log_p_u, multivariate_normal(np.zeros(2)).logpdf(u).sum())


def _log_density(fn, name, value):
    """``fn()``'s return and its log density in ``name``'s coordinate (the site's own
    log probability plus every factor), as the model computes them."""
    with handlers.trace() as trace, handlers.substitute(data={name: value}):
        out = fn()
    total = sum(float(np.sum(site["fn"].log_prob(site["value"])))
                for site in trace.values() if site["type"] == "sample")
    return out, total


@pytest.mark.parametrize("tau", [(0.3, 0.2), (-0.05, 1e-3), (0.0, 0.0), (2.0, -0.9)])
def test_whitened_population_means_are_an_exact_change_of_variables(tau):
    """mu = m(tau) + G(tau) eta: the model's density of eta is the prior of mu times
    |det dmu/deta| (autodiff), and mu does not change with the spreads' signs."""
    import jax

    from granular_hammer.inference.model import _pooled_population

    rng = np.random.default_rng(3)
    n = 4
    centre = np.array([1.5, 2.4]) + rng.normal(0, 0.2, (n, 2))
    a = rng.normal(size=(n, 2, 2))
    precision = np.einsum("eij,ekj->eik", a, a) * 1e4 + 10 * np.eye(2)
    precision[0] = 0.0  # a series without a usable block
    priors = Priors()
    eta = np.array([0.7, -1.3])

    def traced(e, t=tau):
        with handlers.substitute(data={sites.ETA_K: e}):
            return jax.numpy.stack(_pooled_population(sites.ETA_K, priors, t, centre,
                                                      precision))

    def means(e, t=tau):
        return np.asarray(traced(e, t))

    mu, log_p_eta = _log_density(lambda: means(eta), sites.ETA_K, eta)
    with handlers.seed(rng_seed=0):
        log_det = np.log(abs(np.linalg.det(np.asarray(jax.jacobian(traced)(eta)))))
    log_prior = (norm.logpdf(mu[0], *priors.log_inertial)
                 + norm.logpdf(mu[1], *priors.log_friction))
    np.testing.assert_allclose(log_p_eta, log_prior + log_det, rtol=1e-10)
    flipped = means(eta, (-tau[0], -tau[1]))
    np.testing.assert_allclose(flipped, mu, rtol=1e-12)
    # eta = 0 is the precision-weighted mean of the centres and the prior (tau = 0)
    if tau == (0.0, 0.0):
        prior_precision = np.diag([priors.log_inertial[1] ** -2, priors.log_friction[1] ** -2])
        total = prior_precision + precision.sum(0)
        expected = np.linalg.solve(total, prior_precision @ np.array(
            [priors.log_inertial[0], priors.log_friction[0]]) + np.einsum(
                "eij,ej->i", precision, centre))
        np.testing.assert_allclose(means(np.zeros(2)), expected, rtol=1e-10)


def test_every_latent_site_of_the_data_centred_hierarchy_has_an_exact_median():
    """The start is the priors' exact medians (no random draws): eta_K's standard
    normal, an Independent of an expanded Normal, included."""
    from granular_hammer.inference.start import exact_median

    problem = prepare(_clean_campaign(n_experiments=3, n_impacts=10))
    n = problem.depth.shape[0]
    problem = replace(problem, centre=np.zeros((n, 2)),
                      centre_precision=np.broadcast_to(np.eye(2) * 1e4, (n, 2, 2)).copy())
    model = model_of(InferenceSettings(), Priors(), problem)
    trace = handlers.trace(handlers.seed(model, 0)).get_trace(problem, likelihood=False)
    latent = {name: site for name, site in trace.items()
              if site["type"] == "sample" and not site["is_observed"]}
    assert sites.ETA_K in latent
    missing = [name for name, site in latent.items() if exact_median(site["fn"]) is None]
    assert missing == [], missing


def _clean_campaign(n_experiments=6, n_impacts=40, seed=0):
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].iloc[:n_experiments]
    data = simulate_dataset(table.reset_index(drop=True), 4.5, 11.0, n_impacts=n_impacts,
                            noise_m=3e-4, seed=seed, solver="closed_form")
    return data


def test_series_centres_come_from_each_series_alone():
    data = _clean_campaign()
    problem = series_centres(prepare(data), InferenceSettings())
    centre, precision = problem.centre, problem.centre_precision
    assert centre.shape == (6, 2) and precision.shape == (6, 2, 2)
    assert np.all(np.linalg.eigvalsh(precision) > 0)
    # each series alone pins log K_z to ~0.1 % and log K_v (marginally) to ~10 %
    sd = np.sqrt(np.diagonal(np.linalg.inv(precision), axis1=1, axis2=2))
    z = (centre - np.log([4.5, 11.0])) / sd
    assert np.all(np.abs(z) < 4), z
    assert np.all(sd[:, 1] < 0.01) and np.all(sd[:, 0] < 0.5)


@pytest.mark.slow
def test_clean_data_sample_without_a_funnel():
    """Zero preparation and impact scatter (the regime where the spreads vanish):
    no divergences, short trajectories and mixing spreads."""
    data = _clean_campaign()
    settings = InferenceSettings(chains=2, warmup=300, draws=300, chain_method="vectorized",
                                 progress_bar=False)
    idata, table, diagnostics, _ = infer(data, settings)
    steps = float(idata.sample_stats["n_steps"].mean())
    assert diagnostics.divergences == 0
    assert steps < 63, steps  # the centred K_z and log-scale spreads took 142
    for name in (sites.TAU_K_V, sites.TAU_K_Z, sites.K_V, sites.K_Z):
        assert table.loc[name, "r_hat"] < 1.05 and table.loc[name, "ess_bulk"] > 80, table


def test_draws_auto_runs_until_the_ess_target_holds():
    data = _clean_campaign(n_experiments=3, n_impacts=25, seed=2)
    settings = InferenceSettings(chains=2, warmup=150, draws="auto", ess_target=150,
                                 max_draws=2000, hierarchical=False, sampler="nuts",
                                 chain_method="vectorized", progress_bar=False)
    idata, table, diagnostics, _ = infer(data, settings)
    n = idata.posterior.sizes["draw"]
    assert n >= 113  # the first check comes after 1.5 x 150 / 2 chains
    if n < settings.max_draws:  # stopped by the rule, not the cap: the targets hold
        population = [name for name in (sites.K_V, sites.K_Z, sites.NOISE, sites.SCATTER)]
        assert (table.loc[population, "ess_bulk"] >= 150).all(), table
        assert (table.loc[population, "ess_tail"] >= 150).all(), table
        assert (table.loc[population, "r_hat"] <= 1.01).all(), table


def _regime_campaign(n_experiments=12, n_impacts=100, seed=0):
    """The clean regime of issue 15: 12 unbounded set-ups x 100 blows of the paper's
    model, no scatter, 0.3 mm photo error rounded to 0.1 mm (benchmarks/regimes.py)."""
    from granular_hammer.data.schema import Dataset

    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].reset_index(drop=True)
    table = table.iloc[np.arange(n_experiments) % len(table)].reset_index(drop=True)
    table["experiment_id"] = [f"e{k:02d}" for k in range(n_experiments)]
    data = simulate_dataset(table, 4.5, 11.0, n_impacts=n_impacts, noise_m=3e-4, seed=seed,
                            solver="closed_form")
    impacts = data.impacts.copy()
    impacts["depth_m"] = np.round(impacts["depth_m"] * 1e4) / 1e4
    return Dataset(data.experiments, impacts, "clean regime")


def test_mode_search_converges_on_many_clean_series():
    """The no-pooling mode of 12 clean series x 100 blows: converged (L-BFGS-B stopped
    at a gradient of 1e3 here, and 7 of 12 series got no usable block), every
    series' centre within 4 of its own sds of the truth."""
    from granular_hammer.inference.mode import mode_and_hessian as _mode_and_hessian
    from granular_hammer.inference.model import Priors, bound_model
    from granular_hammer.inference.potential import potential as _potential
    from granular_hammer.inference.settings import solver_for

    settings = InferenceSettings()
    problem = prepare(_regime_campaign())
    model = bound_model(Priors(), "none", settings.lambda_mode,
                        solver_for(settings, problem), settings.noise, True, False)
    pot = _potential(model, problem)
    x, hessian, converged = _mode_and_hessian(pot, problem)
    assert converged
    gradient = np.asarray(pot.value_and_grad(problem, x)[1])
    assert 0.5 * gradient @ np.linalg.solve(np.asarray(hessian), gradient) < 1e-6
    centred = series_centres(problem, settings)
    sd = np.sqrt(np.diagonal(np.linalg.inv(centred.centre_precision), axis1=1, axis2=2))
    z = (centred.centre - np.log([4.5, 11.0])) / sd
    assert np.all(np.abs(z) < 4), z


def test_saddle_free_inverse_is_what_scipy_s_bfgs_accepts():
    """SciPy's BFGS refuses a hess_inv0 that is not symmetric to the bit
    (scipy.linalg.issymmetric, then a Cholesky factor). On an AVX2 machine (AMD EPYC,
    2026-12-17) V S V^T + (V S V^T)^T with the two products computed apart was not,
    for 55 of these 140 matrices (and for the tiny campaign's 15 x 15 Hessian, which
    failed every hierarchical fit there)."""
    from scipy.linalg import cholesky, issymmetric

    from granular_hammer.inference.mode import saddle_free as _saddle_free

    rng = np.random.default_rng(0)
    for n in range(2, 30):
        for _ in range(5):
            q, _ = np.linalg.qr(rng.standard_normal((n, n)))
            curvature = np.exp(rng.uniform(-3, 14, n)) * rng.choice([-1, 1], n)
            hessian = (q * curvature) @ q.T
            inverse = _saddle_free(0.5 * (hessian + hessian.T), power=-1.0)
            assert issymmetric(inverse), n
            cholesky(inverse)
            # |H|^-1 with the eigenvalues floored at 1
            expected = (q / np.maximum(np.abs(curvature), 1.0)) @ q.T
            np.testing.assert_allclose(inverse, expected, atol=1e-9)


def test_laplace_start_of_the_hierarchy_converges_on_clean_data():
    from granular_hammer.inference.fit import choose_parameterisation, laplace_start

    settings = InferenceSettings()
    centred = series_centres(prepare(_clean_campaign()), settings)
    assert choose_parameterisation(centred)[0] == "data-centred"
    start = laplace_start(centred, settings)
    assert start.converged
    assert np.all(np.linalg.eigvalsh(np.asarray(start.covariance)) > 0)


def test_hierarchy_s_mode_search_starts_from_the_no_pooling_fit_for_any_seed():
    """Seeds 0-2 on 12 clean series x 100 blows: the mode search from the no-pooling
    fit converges to one mode (the same potential to 1e-6 nats, every experiment's
    K_v within 5 % of the true 4.5). From the prior's bulk alone (its medians from 15
    random prior draws) seed 1 ended at potential -7287 against -7974, K_v from 0.0003
    to 29, and sampling never left that point (R-hat 23)."""
    import jax.numpy as jnp


    problem = prepare(_regime_campaign())
    energies = []
    for seed in (0, 1, 2):
        settings = InferenceSettings(seed=seed)
        centred, separate = no_pooling(problem, settings)
        start = laplace_start(centred, settings, separate=separate)
        assert start.converged, seed
        pot = potential(model_of(settings, Priors(), centred), centred)
        energies.append(float(pot.energy(centred, start.x)))
        kv = np.asarray(pot.constrain_all(centred, jnp.stack([start.x]))[sites.K_V_EXPERIMENT])
        np.testing.assert_allclose(kv, 4.5, rtol=0.05)
    np.testing.assert_allclose(energies, energies[0], rtol=0, atol=1e-6)


def test_pooling_decides_which_prefactors_are_latent():
    """Complete pooling: population K only; none: each experiment's own K and no
    spread; partial: spreads and per-experiment sites. Anything else (the boolean of
    old) is refused by name."""
    from granular_hammer.inference.model import bound_model

    problem = prepare(_clean_campaign(n_experiments=3, n_impacts=15))
    latent = {}
    for pooling in ("partial", "complete", "none"):
        with handlers.seed(rng_seed=0):
            trace = handlers.trace(bound_model(pooling=pooling)).get_trace(
                problem, likelihood=False)
        latent[pooling] = {name for name, site in trace.items()
                           if site["type"] == "sample" and not site["is_observed"]}
    assert sites.LOG_K_V_EXPERIMENT in latent["none"] and sites.TAU_K_V_SIGNED not in latent["none"]
    assert not any(name in latent["complete"] for name in (
        sites.LOG_K_V_EXPERIMENT, sites.LOG_K_Z_EXPERIMENT, sites.EPS_K_V, sites.TAU_K_V_SIGNED))
    assert {sites.TAU_K_V_SIGNED, sites.TAU_K_Z} <= latent["partial"]
    for bad in (True, "separate"):
        with pytest.raises(ValueError, match="unknown pooling"):
            handlers.trace(handlers.seed(bound_model(pooling=bad), 0)).get_trace(problem)


def test_unconstrained_start_is_initialize_models():
    """The compiled start equals numpyro's eager ``initialize_model`` (pooled, both
    hierarchies, no pooling)."""
    import jax
    from numpyro.infer.util import initialize_model

    from granular_hammer.inference.fit import init_to_prior_bulk, unconstrained_start
    from granular_hammer.inference.model import Priors, bound_model

    problem = prepare(_clean_campaign(n_experiments=3, n_impacts=15))
    centred = series_centres(problem, InferenceSettings())
    for pooling, data in (("partial", problem), ("partial", centred), ("complete", problem),
                          ("none", problem)):
        model = bound_model(Priors(), pooling, "janssen", "closed_form", "process")
        ref = initialize_model(jax.random.PRNGKey(0), model, model_args=(data,),
                               init_strategy=init_to_prior_bulk()).param_info.z
        new = unconstrained_start(model, data)
        assert set(ref) == set(new)
        for name in ref:
            np.testing.assert_allclose(np.asarray(new[name]), np.asarray(ref[name]),
                                       rtol=0, atol=1e-12)


def test_a_cached_potential_starts_each_data_set_from_its_own_start():
    """The data-centred prior depends on each data set's centres: a potential
    compiled for one data set must start another of the same shape from that one's
    own start (a start cached with the potential sent the third of three regime fits
    to the tree-depth limit)."""
    import jax
    from jax.flatten_util import ravel_pytree
    from numpyro.infer.util import initialize_model


    settings = InferenceSettings()
    first = series_centres(prepare(_clean_campaign(n_experiments=3, n_impacts=15)), settings)
    second = series_centres(prepare(_clean_campaign(n_experiments=3, n_impacts=15, seed=5)),
                            settings)
    second = replace(second, centre=second.centre + 0.3)
    model = model_of(settings, Priors(), first)
    pot = potential(model, first)
    assert potential(model, second) is pot  # one compilation for both
    for data in (first, second):
        ref = initialize_model(jax.random.PRNGKey(0), model, model_args=(data,),
                               init_strategy=init_to_prior_bulk()).param_info.z
        np.testing.assert_allclose(np.asarray(pot.start(data)), ravel_pytree(ref)[0],
                                   rtol=1e-12, atol=1e-12)  # compiled against eager
    assert not np.allclose(pot.start(first), pot.start(second))


def test_rewhiten_corrects_a_wrong_direction():
    from granular_hammer.inference.sampling import rewhiten

    rng = np.random.default_rng(3)
    dim, n = 30, 200  # 4 chains x 50 draws of the second half of a phase
    x0, chol = rng.normal(size=dim), np.diag(rng.uniform(0.5, 2.0, dim))
    z = rng.normal(size=(n, dim))
    z[:, 4] = 4.0 * z[:, 4] + 1.0  # one direction 4x too narrow in sd, its mean off by 1
    new_x0, new_chol = rewhiten(z, x0, chol)
    variance = (new_chol @ new_chol.T)[4, 4] / chol[4, 4] ** 2
    assert 9 < variance < 20, variance  # 16, shrunk towards 1 by dim / (n + dim)
    assert abs((new_x0 - x0)[4] / chol[4, 4] - 1.0) < 0.4
    others = np.delete(np.diag(new_chol @ new_chol.T) / np.diag(chol) ** 2, 4)
    assert np.all((others > 0.6) & (others < 1.5)), others  # the rest stays near 1


def test_whitening_factor_survives_a_covariance_cholesky_cannot_factor():
    """A Laplace covariance spanning more than 1/eps (a scale whose curvature is huge)
    made Cholesky return NaN and the sampler ran on NaN: the factor falls back to the
    eigenvector square root, and is Cholesky's own wherever that works."""
    import jax.numpy as jnp

    from granular_hammer.inference.sampling import whitening_factor

    rng = np.random.default_rng(0)
    rotation, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    # rounding leaves an eigenvalue of -1e-17 where the exact one is positive and tiny
    covariance = (rotation * np.array([1.0, 0.3, 1e-3, 1e-9, 1e-17, -1e-17])) @ rotation.T
    assert not np.all(np.isfinite(np.asarray(jnp.linalg.cholesky(covariance))))
    for cholesky in (np.linalg.cholesky, jnp.linalg.cholesky):
        factor = whitening_factor(covariance, cholesky)
        assert np.all(np.isfinite(factor))
        # exact but for the eigenvalues below 1e-12 of the largest, raised to that floor
        np.testing.assert_allclose(factor @ factor.T, covariance, rtol=0, atol=2e-12)
    good = covariance + 0.1 * np.eye(6)
    assert np.array_equal(whitening_factor(good), np.linalg.cholesky(good))


def test_jittered_starts_are_pulled_in_where_the_potential_explodes():
    """A chain's start where the potential is not finite, or far above the centre's,
    is halved towards the centre; a centre without a finite potential is an error,
    not 1000 iterations of NaN."""
    import jax
    import jax.numpy as jnp

    from granular_hammer.inference.sampling import (
        START_EXCESS_NATS,
        SamplerStartError,
        _finite_starts,
    )

    def potential(data, x):  # a Gaussian inside |x_0| < 0.1, NaN outside
        return jnp.where(jnp.abs(x[0]) < 0.1, 0.5 * jnp.sum(x**2) * data, jnp.nan)

    value_and_grad = jax.jit(jax.value_and_grad(lambda d, x: potential(d, x), argnums=1))

    def vg(data, x):
        return potential(data, x), value_and_grad(data, x)

    z = np.array([[0.05, 1.0], [0.8, -1.0], [3.0, 2.0]])
    starts = _finite_starts(vg, 1.0, np.zeros(2), np.eye(2), z)
    np.testing.assert_array_equal(starts[0], z[0])  # already fine: untouched
    for row, original in zip(starts[1:], z[1:], strict=True):
        assert abs(row[0]) < 0.1 and np.isclose(row[1] / original[1], row[0] / original[0])
    # far above the centre (a finite 1e40) is pulled in as well
    starts = _finite_starts(vg, 1e40, np.zeros(2), np.eye(2), np.array([[0.05, 1.0]]))
    assert float(potential(1e40, starts[0])) <= START_EXCESS_NATS
    with pytest.raises(SamplerStartError, match="not finite"):
        _finite_starts(vg, 1.0, np.array([0.5, 0.0]), np.eye(2), z)


def test_constrained_draws_in_blocks_equal_one_call():

    problem = prepare(_clean_campaign(n_experiments=2, n_impacts=10))
    model = model_of(InferenceSettings(hierarchical=False), Priors(), problem)
    pot = potential(model, problem)
    start = np.asarray(pot.start(problem))
    xs = start + 0.1 * np.random.default_rng(0).normal(size=(CONSTRAIN_BLOCK + 5, start.size))
    blocks = constrained(pot, problem, xs)
    one = pot.constrain_all(problem, xs)
    for name, value in one.items():
        np.testing.assert_allclose(blocks[name], np.asarray(value), rtol=1e-12, atol=0)


def test_constrained_draws_from_the_prior_alone_equal_the_full_models():
    """With process noise the compiled constraining map runs the model without its
    likelihood; every site and deterministic must equal the full model's."""
    import jax
    from numpyro.infer.util import constrain_fn


    settings = InferenceSettings()
    data = series_centres(prepare(_clean_campaign(n_experiments=3, n_impacts=15)), settings)
    model = model_of(settings, Priors(), data)
    assert model.keywords["noise"] == "process"
    pot = potential(model, data)
    xs = pot.start(data) + 0.1 * jax.random.normal(jax.random.PRNGKey(2), (3, 12))
    fast = pot.constrain_all(data, xs)
    for k, x in enumerate(xs):
        full = constrain_fn(model, (data,), {}, pot.unravel(x), return_deterministic=True)
        assert set(full) == set(fast)
        for name, value in full.items():
            np.testing.assert_allclose(np.asarray(fast[name][k]), np.asarray(value),
                                       rtol=1e-12, atol=1e-15)


def test_host_layout_is_jax_s_ravel_of_the_sites():
    """The potential's NumPy layout (host code's unravel and ravel) lays the sites out
    as JAX's ``ravel_pytree`` does, on the data-centred hierarchy's many sites; a
    stack of vectors unravels row by row."""
    from jax.flatten_util import ravel_pytree

    problem = series_centres(prepare(_clean_campaign()), InferenceSettings())
    pot = potential(model_of(InferenceSettings(), Priors(), problem), problem)
    flat = np.asarray(pot.start(problem))
    flat = flat + np.arange(flat.size)  # every coordinate distinct
    values = pot.layout.unravel(flat)
    reference = pot.unravel(flat)
    assert list(values) == sorted(reference) and len(values) > 5
    assert pot.layout.size == flat.size
    for name, value in reference.items():
        np.testing.assert_array_equal(values[name], np.asarray(value))
    np.testing.assert_array_equal(pot.layout.ravel(values), ravel_pytree(reference)[0])
    rows = pot.layout.unravel(np.stack([flat, 2 * flat]))
    for name, value in values.items():
        np.testing.assert_array_equal(rows[name][1], 2 * value)
