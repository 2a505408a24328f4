"""The Kalman-filter likelihood against brute-force marginalisation of the latent depths."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp

import granular_hammer as gh
from granular_hammer.inference.kalman import (
    SeriesParameters,
    innovation_log_densities,
    series_log_likelihood,
)


def _monte_carlo_log_likelihood(experiment, prefactors, depth, sigma, scatter, n_samples, seed,
                                chunk=10_000):
    """log p(y_1..y_n) = log E_eta[prod N(y_k | z_k(eta), sigma^2)], by simulation."""
    rng = np.random.default_rng(seed)
    n = len(depth)
    batch = gh.stack_experiments([experiment] * chunk)
    simulate = jax.jit(lambda f: gh.campaign_series(batch, prefactors, n, method="closed_form",
                                                    increment_factors=f).depth)
    log_p = []
    for _ in range(n_samples // chunk):
        z = np.asarray(simulate(jnp.exp(scatter * rng.standard_normal((chunk, n)))))
        log_p.append((-0.5 * ((depth - z) / sigma) ** 2 - np.log(sigma)
                      - 0.5 * np.log(2 * np.pi)).sum(1))
    return logsumexp(np.concatenate(log_p)) - np.log(n_samples)


@pytest.mark.parametrize("scatter", [0.02, 0.1])
def test_kalman_filter_matches_brute_force_marginalisation(scatter):
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(6.0, 15.0)
    sigma, n = 1.0e-3, 4
    rng = np.random.default_rng(3)
    truth = gh.campaign_series(gh.stack_experiments([experiment]), prefactors, n,
                               method="closed_form",
                               increment_factors=np.exp(scatter * rng.standard_normal((1, n))))
    depth = np.asarray(truth.depth[0]) + sigma * rng.standard_normal(n)
    theta = SeriesParameters(*jnp.array([6.0, 15.0, 1.0, sigma, scatter]))
    ekf = float(series_log_likelihood(theta, experiment, jnp.asarray(depth), jnp.ones(n, bool),
                                      False))
    reference = _monte_carlo_log_likelihood(experiment, prefactors, depth, sigma, scatter,
                                            200_000, seed=4)
    # Linearisation and a Gaussian stand-in for the log-normal factor: small, stated error.
    assert abs(ekf - reference) < 0.02, (ekf, reference)


def test_zero_scatter_recovers_measurement_only_likelihood():
    experiment = gh.Experiment(0.05, 0.46, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(6.0, 15.0)
    model = gh.closed_form_series(experiment, prefactors, 20).depth
    depth = model + 3e-4 * jnp.asarray(np.random.default_rng(0).standard_normal(20))
    mask = jnp.ones(20, bool).at[5].set(False)
    per_impact = innovation_log_densities(SeriesParameters(6.0, 15.0, 1.0, 3e-4, 0.0), experiment,
                                          depth, mask, False)
    expected = -0.5 * ((depth - model) / 3e-4) ** 2 - jnp.log(3e-4) - 0.5 * np.log(2 * np.pi)
    np.testing.assert_allclose(per_impact, jnp.where(mask, expected, 0.0), rtol=1e-9, atol=1e-9)


def test_filter_gradient_matches_finite_differences():
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, container_diameter=0.09)
    depth = gh.closed_form_series(experiment, gh.Prefactors(6.0, 15.0, 0.025), 15,
                                  law=True).depth
    mask = jnp.ones(15, bool)

    def f(log_theta):
        return series_log_likelihood(SeriesParameters(*jnp.exp(log_theta)), experiment,
                                     depth + 2e-4, mask, True)

    x = jnp.log(jnp.array([5.0, 14.0, 0.03, 3e-4, 0.05]))
    grad = jax.grad(f)(x)
    for i in range(5):
        e = jnp.zeros(5).at[i].set(1e-6)
        fd = (f(x + e) - f(x - e)) / 2e-6
        np.testing.assert_allclose(grad[i], fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("confined", [False, True])
@pytest.mark.parametrize("include_weight", [False, True])
def test_closed_form_slope_matches_ode_filter(confined, include_weight):
    """The closed form's own dz_N/dz_{N-1} (implicit function theorem) and its
    derivatives against the ODE solver differentiated by jax.jvp, filter and all."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, container_diameter=0.09)
    options = gh.SolverOptions(adaptive=include_weight, rtol=1e-12, atol=1e-14)
    depth = gh.closed_form_series(experiment, gh.Prefactors(6.0, 15.0, 0.025), 15,
                                  law=confined, include_weight=include_weight).depth
    mask = jnp.ones(15, bool).at[4].set(False)
    theta = jnp.array([5.0, 14.0, 0.03, 3e-4, 0.05])

    def f(t, method):
        return series_log_likelihood(SeriesParameters(*t), experiment, depth + 2e-4, mask,
                                     confined, method, options, include_weight)

    # Forward mode, as the likelihood does it (the adaptive ODE loop is forward-only).
    exact = f(theta, "closed_form"), jax.jacfwd(f)(theta, "closed_form")
    ode = f(theta, "diffrax"), jax.jacfwd(f)(theta, "diffrax")
    assert np.isfinite(exact[0])
    np.testing.assert_allclose(exact[0], ode[0], rtol=1e-10)
    np.testing.assert_allclose(exact[1], ode[1], rtol=1e-6, atol=1e-6 * np.abs(exact[1]).max())


def test_a_failed_newton_solve_is_not_silent(monkeypatch):
    """One Newton iteration cannot converge: every blow's density must become NaN
    (NUTS then treats the point as divergent) instead of a wrong finite number."""
    from granular_hammer.physics import closed_form

    experiment = gh.Experiment(0.05, 0.46, 0.209, 0.255, 1550.0)
    depth = gh.closed_form_series(experiment, gh.Prefactors(6.0, 15.0), 10).depth
    theta = SeriesParameters(6.0, 15.0, 1.0, 3e-4, 0.05)
    mask = jnp.ones(10, bool).at[3].set(False)
    good = innovation_log_densities(theta, experiment, depth, mask, False)
    assert np.all(np.isfinite(good))
    monkeypatch.setattr(closed_form, "_NEWTON_ITERATIONS", 1)
    bad = innovation_log_densities(theta, experiment, depth, mask, False)
    assert np.all(np.isnan(bad))


def test_the_increment_factor_has_median_one_and_the_filter_says_so():
    """The convention (docs: conventions): each blow's increment is multiplied by
    exp(s eta), median one, mean exp(s^2/2), in the simulator and in the filter's
    predicted mean alike; ``scatter_convention="mean-one"`` makes data whose mean
    increment is the deterministic one (benchmarks/scatter_convention.py fits them).
    Monte Carlo over 4000 first blows, to 4 standard errors."""
    import pandas as pd

    from granular_hammer.data.replica import replica_experiments
    from granular_hammer.data.synthetic import simulate_dataset

    s, copies = 0.15, 4000
    one = replica_experiments().iloc[[0]]
    table = pd.concat([one] * copies, ignore_index=True)
    table["experiment_id"] = [f"e{i}" for i in range(copies)]
    z0 = float(one["initial_depth_m"].iloc[0])
    exact = simulate_dataset(one, 6.0, 15.0, n_impacts=1, solver="closed_form")
    step = float(exact.impacts["depth_m"].iloc[0]) - z0
    ratios = {}
    for convention in ("median-one", "mean-one"):
        data = simulate_dataset(table, 6.0, 15.0, n_impacts=1, increment_scatter=s,
                                   seed=5, solver="closed_form",
                                   scatter_convention=convention)
        factor = (data.impacts["depth_m"].to_numpy() - z0) / step
        ratios[convention] = (factor.mean(), factor.std() / np.sqrt(copies))
        assert np.median(factor) == pytest.approx(
            1.0 if convention == "median-one" else np.exp(-s**2 / 2), abs=0.01)
    mean, error = ratios["median-one"]
    assert abs(mean - np.exp(s**2 / 2)) < 4 * error
    mean, error = ratios["mean-one"]
    assert abs(mean - 1.0) < 4 * error
    # the filter's predicted mean of the first blow is the median-one mean
    experiment = gh.Experiment(*(float(one[c].iloc[0]) for c in (
        "impactor_diameter_m", "impactor_mass_kg", "hammer_mass_kg", "drop_height_m",
        "bulk_density_kg_m3")), initial_depth=z0)
    assert np.exp(s**2 / 2) * step == pytest.approx(_filter_first_step(experiment, s), rel=1e-6)
    with pytest.raises(ValueError, match="scatter_convention"):
        simulate_dataset(one, 6.0, 15.0, n_impacts=1, scatter_convention="mean")


def _filter_first_step(experiment, scatter):
    """The filter's predicted mean increment of the first blow: the vertex of its
    Gaussian innovation density, a parabola in the measured depth, through three points."""
    from granular_hammer.physics.laws import law_index

    params = SeriesParameters(jnp.asarray(6.0), jnp.asarray(15.0), None, jnp.asarray(1e-4),
                              jnp.asarray(scatter))

    def density(y):
        return innovation_log_densities(params, experiment, jnp.atleast_1d(y),
                                        jnp.ones(1, bool), law_index("lateral"))[0]

    z0, h = float(experiment.initial_depth), 1e-3
    low, mid, high = (float(density(jnp.asarray(z0 + k * h))) for k in (-1, 0, 1))
    return h * (low - high) / (2 * (low - 2 * mid + high))
