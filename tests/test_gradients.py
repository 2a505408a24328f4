"""Gradients through the impact chain: finite differences, closed-form gradients,
and no NaN/inf at the edges of the domain."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import granular_hammer as gh

BOTH_MODES = gh.SolverOptions(adjoint=diffrax.DirectAdjoint())


def _final_depth(theta, confined=False, options=BOTH_MODES, method="diffrax", n=10):
    kv, kz, lam, d, h = theta
    experiment = gh.Experiment(d, 0.21, 0.209, h, 1550.0)
    prefactors = gh.Prefactors(kv, kz, lam)
    series = gh.impact_series(experiment, prefactors, n, confined, options, method, check=False)
    return series.depth[-1]


def _final_depth_log(log_theta, confined=False, method="diffrax"):
    # log parameters put all directions on one scale for finite differences
    return _final_depth(jnp.exp(log_theta), confined, BOTH_MODES, method)


THETA = jnp.array([6.0, 15.0, 0.06, 0.033, 0.255])


@pytest.mark.parametrize("method", ["diffrax", "closed_form"])
@pytest.mark.parametrize("confined", [False, True])
def test_check_grads_through_chain_fwd_and_rev(confined, method):
    check_grads(lambda t: _final_depth_log(t, confined, method), (jnp.log(THETA),), order=1,
                modes=("fwd", "rev"), eps=1e-5, atol=1e-8, rtol=1e-6)


def test_forward_mode_adjoint_matches_reverse():
    fwd = jax.jacfwd(lambda t: _final_depth(t, options=gh.SolverOptions(
        adjoint=diffrax.ForwardMode())))(THETA)
    rev = jax.grad(lambda t: _final_depth(t, options=gh.SolverOptions()))(THETA)
    np.testing.assert_allclose(fwd, rev, rtol=1e-10, atol=1e-14)


def _campaign_loss(kv, kz, lam, method, confined):
    experiments = gh.stack_experiments([
        gh.Experiment(0.05, 0.46, 0.209, 0.255, 1550.0),
        gh.Experiment(0.033, 0.21, 0.209, 0.1, 4800.0),
        gh.Experiment(0.016, 0.06, 0.209, 0.4, 570.0),
    ])
    prefactors = gh.Prefactors(kv, kz, lam)
    series = gh.campaign_series(experiments, prefactors, 40, confined, method=method)
    return jnp.sum(series.depth**2)


@pytest.mark.parametrize("confined", [False, True])
def test_diffrax_gradient_equals_closed_form_gradient_through_vmap(confined):
    args = (6.0, 15.0, 0.07)
    g_ode = jax.grad(_campaign_loss, argnums=(0, 1, 2))(*args, "diffrax", confined)
    g_exact = jax.grad(_campaign_loss, argnums=(0, 1, 2))(*args, "closed_form", confined)
    for a, b in zip(g_ode, g_exact, strict=True):
        assert np.isfinite(a) and np.isfinite(b)
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-12)
    if not confined:
        assert float(g_exact[2]) == 0.0  # lambda does not enter the unbounded law


def test_check_grads_through_vmap_campaign():
    check_grads(lambda kv, kz: _campaign_loss(kv, kz, 0.07, "diffrax", False), (6.0, 15.0),
                order=1, modes=("rev",), atol=1e-7, rtol=1e-5)


def test_gradient_wrt_experiment_parameters():
    def final(d, m0, h, rho, z0, method):
        experiment = gh.Experiment(d, m0, 0.209, h, rho, initial_depth=z0)
        return gh.impact_series(experiment, gh.Prefactors(6.0, 15.0), 20, method=method,
                                check=False).depth[-1]

    args = (0.033, 0.21, 0.255, 1550.0, 0.05)
    g_ode = jax.grad(final, argnums=range(5))(*args, "diffrax")
    g_exact = jax.grad(final, argnums=range(5))(*args, "closed_form")
    np.testing.assert_allclose(g_ode, g_exact, rtol=1e-7)
    # signs the paper reports: deeper with energy, shallower with d and rho
    assert g_exact[2] > 0 and g_exact[0] < 0 and g_exact[3] < 0


EDGES = {
    "tiny K_z": dict(kz=1e-6),
    "large lambda": dict(lam=1e3, confined=True),
    "tiny drop height": dict(h=1e-6),
    "one impact": dict(n=1),
}


@pytest.mark.parametrize("edge", EDGES.values(), ids=EDGES.keys())
@pytest.mark.parametrize("method", ["diffrax", "closed_form"])
def test_no_nan_gradient_at_edges(edge, method):
    kz, lam, h = edge.get("kz", 15.0), edge.get("lam", 0.06), edge.get("h", 0.255)
    confined, n = edge.get("confined", False), edge.get("n", 10)
    theta = jnp.array([6.0, kz, lam, 0.033, h])
    value = _final_depth(theta, confined, gh.SolverOptions(), method, n)
    grad = jax.grad(_final_depth)(theta, confined, gh.SolverOptions(), method, n)
    assert np.isfinite(value) and np.all(np.isfinite(grad)), grad
    vmapped = jax.vmap(jax.grad(_final_depth), in_axes=(0, None, None, None, None))(
        jnp.stack([theta, THETA]), confined, gh.SolverOptions(), method, n)
    assert np.all(np.isfinite(vmapped))


def test_masked_likelihood_gradient_is_finite_when_impactor_cannot_stop():
    experiments = gh.stack_experiments([gh.Experiment(0.05, 0.46, 0.209, 0.255, 1550.0)] * 2)

    def loglik(kz):
        series = gh.campaign_series(experiments, gh.Prefactors(6.0, kz), 5)
        safe = jnp.where(series.valid[:, None], series.depth, 0.0)
        return jnp.where(jnp.all(series.valid), -jnp.sum(safe**2), -jnp.inf)

    assert float(loglik(0.0)) == -np.inf
    assert np.isfinite(float(jax.grad(loglik)(0.0)))
    assert np.isfinite(float(jax.grad(loglik)(15.0)))
