"""The diffrax model against independent references: closed forms, a time-domain
event solve, exact friction-only identities and asymptotic scalings."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import granular_hammer as gh
from conftest import paper_corners
from granular_hammer.physics.closed_form import closed_form_campaign, friction_only_depths
from granular_hammer.physics.solvers import UnrolledERK

TOLERANCE = 1e-9  # [m], the agreement the issue asks for over 125 blows


@pytest.mark.parametrize("confined", [False, True])
@pytest.mark.parametrize("include_weight", [False, True])
def test_diffrax_matches_closed_form_over_paper_ranges(confined, include_weight):
    experiments = paper_corners()
    prefactors = gh.Prefactors(6.0, 15.0, janssen_length=0.08)
    # Near the weight limit the resistance at rest is a small difference and the
    # first blow goes deep: fixed steps need ~50 there, so the weight runs use the
    # adaptive controller (as SolverOptions recommends).
    options = gh.SolverOptions(adaptive=include_weight, rtol=1e-12, atol=1e-14)
    ode = gh.campaign_series(experiments, prefactors, 125, confined, options,
                             include_weight=include_weight)
    exact = closed_form_campaign(experiments, prefactors, 125, confined, include_weight)
    np.testing.assert_array_equal(ode.came_to_rest, exact.came_to_rest)
    # Newton converged on every blow (rounding at the root once made it bisect away).
    assert np.all(np.asarray(exact.solver_succeeded)[np.asarray(exact.came_to_rest)])
    valid = np.asarray(ode.valid)
    # Heavy impactors in light beds cannot rest at z0 once the weight counts.
    assert valid.sum() >= (16 if not include_weight else 6)
    err = np.abs(np.asarray(ode.depth)[valid] - np.asarray(exact.depth)[valid])
    assert err.max() < TOLERANCE, err.max()
    assert np.all(np.isinf(np.asarray(ode.depth)[~valid]))


def test_tip_pressure_matches_closed_form(fig1b):
    prefactors = gh.Prefactors(6.0, 15.0, K_p=3.0)
    ode = gh.impact_series(fig1b, prefactors, 125)
    exact = gh.closed_form_series(fig1b, prefactors, 125)
    assert float(jnp.max(jnp.abs(ode.depth - exact.depth))) < TOLERANCE
    plain = gh.closed_form_series(fig1b, gh.Prefactors(6.0, 15.0), 125)
    assert bool(jnp.all(exact.depth < plain.depth))  # extra resistance, shallower


@pytest.mark.parametrize("friction", [1e-4, 1e-2, 1.0])
def test_weak_friction_stays_accurate(fig1b, friction):
    # Inertia-dominated blows: dz/ds ~ 1/s, where fixed steps in s would be off by metres.
    prefactors = gh.Prefactors(6.0, friction)
    ode = gh.impact_series(fig1b, prefactors, 125)
    exact = gh.closed_form_series(fig1b, prefactors, 125)
    assert float(jnp.max(jnp.abs(ode.depth - exact.depth))) < 1e-8


def test_adaptive_solver_matches_closed_form(fig1b, paper_prefactors):
    options = gh.SolverOptions(adaptive=True, rtol=1e-12, atol=1e-14)
    ode = gh.impact_series(fig1b, paper_prefactors, 125, options=options)
    exact = gh.closed_form_series(fig1b, paper_prefactors, 125)
    assert float(jnp.max(jnp.abs(ode.depth - exact.depth))) < 1e-10


def test_step_convergence_order(fig1b):
    """Fixed-step Tsit5 error falls at (at least) 4th order in the step count."""
    experiment = gh.Experiment(0.016, 0.06, 0.209, 0.5, 570.0)  # hardest paper corner
    prefactors = gh.Prefactors(6.0, 15.0)
    exact = gh.closed_form_series(experiment, prefactors, 50).depth
    errors = [float(jnp.max(jnp.abs(gh.impact_series(
        experiment, prefactors, 50, options=gh.SolverOptions(steps=n)).depth - exact)))
        for n in (4, 8, 16)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.5), orders


@pytest.mark.parametrize("options", [
    dict(loop="scan"), dict(loop="diffeqsolve"),
    dict(adaptive=True, rtol=1e-12, atol=1e-14), dict(steps=3, base=diffrax.Dopri8())])
def test_unrolled_stages_equal_the_diffrax_solver(fig1b, options):
    """UnrolledERK is diffrax's tableau with the stage loop written out: same numbers."""
    base = options.pop("base", diffrax.Tsit5())
    prefactors = gh.Prefactors(6.0, 15.0)
    looped = gh.impact_series(fig1b, prefactors, 60, options=gh.SolverOptions(
        solver=base, **options)).depth
    unrolled = gh.impact_series(fig1b, prefactors, 60, options=gh.SolverOptions(
        solver=UnrolledERK(base), **options)).depth
    np.testing.assert_allclose(unrolled, looped, rtol=1e-14, atol=0)


def test_unrolled_solver_refuses_implicit_tableaus():
    with pytest.raises(ValueError, match="explicit"):
        UnrolledERK(diffrax.Kvaerno5())


@pytest.mark.parametrize("confined", [False, True])
@pytest.mark.parametrize("include_weight", [False, True])
def test_energy_domain_matches_time_domain_event_solve(confined, include_weight):
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(6.0, 15.0, janssen_length=0.06)
    for start in (0.05, 0.09, 0.15):
        depth, ok = gh.rest_depth(start, experiment, prefactors, confined,
                                  include_weight=include_weight)
        reference, stop_time = gh.time_domain_rest_depth(start, experiment, prefactors, confined,
                                                         include_weight)
        assert bool(ok)
        assert float(stop_time) > 0
        assert abs(float(depth - reference)) < TOLERANCE


def test_unbounded_friction_only_cubic_identity(fig1b):
    # K_v -> 0: drag negligible; z_N^3 - z_0^3 = 3 N (T0 v_i)^2 L0 exactly.
    kv = 1e-12
    prefactors = gh.Prefactors(kv, 15.0)
    depth = gh.impact_series(fig1b, prefactors, 125).depth
    n = jnp.arange(1, 126)
    t0, l0, vi = (fig1b.friction_time(kv, 15.0), fig1b.inertial_length(kv),
                  fig1b.impact_velocity)
    expected = jnp.cbrt(fig1b.initial_depth**3 + 3 * n * (t0 * vi) ** 2 * l0)
    assert float(jnp.max(jnp.abs(depth - expected))) < TOLERANCE
    assert float(jnp.max(jnp.abs(friction_only_depths(fig1b, prefactors, 125) - expected))) < 1e-15


def test_confined_friction_only_logarithmic_law():
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, container_diameter=0.1)
    kv, kz, lam = 1e-12, 15.0, 0.04
    depth = gh.impact_series(experiment, gh.Prefactors(kv, kz, lam), 125, law=True).depth
    n = jnp.arange(1, 126)
    t0, l0, vi = (experiment.friction_time(kv, kz), experiment.inertial_length(kv),
                  experiment.impact_velocity)
    expected = lam * jnp.log(jnp.exp(experiment.initial_depth / lam) + n * vi**2 * l0 * t0**2
                             / lam**3)
    assert float(jnp.max(jnp.abs(depth - expected))) < TOLERANCE


def test_unbounded_local_slope_tends_to_one_third():
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, initial_depth=0.005)
    depth = np.asarray(gh.impact_series(experiment, gh.Prefactors(6.0, 15.0), 8000).depth)
    n = np.arange(1, 8001)
    slope = np.gradient(np.log(depth - experiment.initial_depth), np.log(n))
    assert abs(slope[-1] - 1 / 3) < 0.01
    assert np.all(np.diff(slope[10:]) < 1e-12)  # falls monotonically towards 1/3


def test_confined_depth_linear_in_log_n():
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, container_diameter=0.09)
    lam = 0.03
    depth = np.asarray(gh.impact_series(experiment, gh.Prefactors(6.0, 15.0, lam), 4000,
                                        law=True).depth)
    # At large N, dz / d ln N -> lambda.
    local = (depth[3999] - depth[1999]) / np.log(2.0)
    assert abs(local / lam - 1.0) < 0.01


def test_shallow_increments_of_order_inertial_length():
    # Weak friction: with the friction frozen at its value F at the start (end)
    # depth, a blow penetrates exactly L0 ln(1 + K_v rho d^2 v_i^2 / F): an upper
    # (lower) bound on the true increment.
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    kv, kz = 6.0, 0.05
    depth = np.asarray(gh.impact_series(experiment, gh.Prefactors(kv, kz), 5).depth)
    l0 = float(experiment.inertial_length(kv))
    z0 = experiment.initial_depth
    drag = kv * 1550.0 * 0.033**2 * float(experiment.impact_velocity) ** 2

    def frozen(z):
        return l0 * np.log1p(drag / (kz * 1550.0 * 9.81 * 0.033 * z**2))

    first = depth[0] - z0
    assert frozen(depth[0]) < first < frozen(z0)
    increments = np.diff(np.concatenate([[z0], depth]))
    # The "linear" regime is a scale, not an identity: increments stay of order L0.
    assert np.all((increments / l0 > 1.0) & (increments / l0 < 10.0))


def test_non_stopping_impactor_is_reported(fig1b):
    with pytest.raises(gh.ImpactorCannotStopError, match="never comes to rest"):
        gh.impact_series(fig1b, gh.Prefactors(6.0, 0.0), 10)
    heavy = gh.Experiment(0.016, 5.0, 0.209, 0.255, 570.0)  # weight 51 N > friction 3 N
    with pytest.raises(gh.ImpactorCannotStopError):
        gh.impact_series(heavy, gh.Prefactors(6.0, 15.0), 10, include_weight=True)
    with pytest.raises(gh.ImpactorCannotStopError):
        gh.closed_form_series(fig1b, gh.Prefactors(6.0, 0.0), 10)

    @jax.jit
    def flagged(kz):
        return gh.impact_series(fig1b, gh.Prefactors(6.0, kz), 10)

    series = flagged(0.0)
    assert not bool(series.came_to_rest) and not bool(series.valid)
    assert bool(jnp.all(jnp.isinf(series.depth)))
    assert not bool(jnp.any(jnp.isnan(series.depth)))


def test_step_budget_exhaustion_is_reported(fig1b, paper_prefactors):
    options = gh.SolverOptions(adaptive=True, rtol=1e-14, atol=1e-16, max_steps=2)
    series = gh.impact_series(fig1b, paper_prefactors, 5, options=options, check=False)
    assert not bool(jnp.all(series.solver_succeeded)) and not bool(series.valid)
    with pytest.raises(RuntimeError, match="step budget"):
        gh.impact_series(fig1b, paper_prefactors, 5, options=options)


def test_derived_scales(fig1b):
    kv, kz = 6.0, 15.0
    m = 0.46 + 0.209
    vi = np.sqrt(2 * 9.81 * 0.255) * 0.209 / m
    l0 = m / (2 * kv * 1550.0 * 0.05**2)
    t0 = np.sqrt(kv * 0.05 / (kz * 9.81))
    assert np.isclose(float(fig1b.impact_velocity), vi, rtol=1e-14)
    assert np.isclose(float(fig1b.inertial_length(kv)), l0, rtol=1e-14)
    assert np.isclose(float(fig1b.crossover_depth(kv, kz)), np.sqrt(3) * vi * t0, rtol=1e-14)
    assert np.isclose(float(fig1b.crossover_impacts(kv, kz)), np.sqrt(3) * t0 * vi / l0,
                      rtol=1e-14)
    assert np.isclose(float(fig1b.impact_energy), 0.52, atol=0.005)  # the paper's 0.52 J
    assert np.isclose(float(fig1b.bagnold_number(0.1, 1.0)), 0.05 / 0.1 / (9.81 * 0.1))


def test_parameter_validation():
    with pytest.raises(ValueError, match="impactor_diameter"):
        gh.Experiment(-0.05, 0.46, 0.209, 0.255, 1550.0)
    with pytest.raises(ValueError, match="initial_depth"):
        gh.Experiment(0.05, 0.46, 0.209, 0.255, 1550.0, initial_depth=-1.0)
    with pytest.raises(ValueError, match="K_v"):
        gh.Prefactors(0.0, 15.0)
    with pytest.raises(ValueError, match="lambda"):
        gh.Prefactors(6.0, 15.0, janssen_length=-1.0)
    with pytest.raises(ValueError, match="steps"):
        gh.SolverOptions(steps=0)


# K_z = 1e4 with K_v = 0.01 is far outside the paper's ranges: there the terms are
# ~1e10 times the residual and the closed form is only good to ~1e-7 m.
@pytest.mark.parametrize("kz, atol", [(0.01, TOLERANCE), (1.0, TOLERANCE), (15.0, TOLERANCE),
                                      (1e4, 2e-7)])
def test_weak_drag_newton_converges_and_matches_the_ode(kz, atol):
    """K_v = 0.01: the closed form's two terms are ~1e8 times their sum, so Newton
    must stop at the residual's rounding floor instead of running out of iterations
    (it did: the sampler saw NaN/inf there and reported spurious divergences)."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(0.01, kz)
    exact = gh.closed_form_series(experiment, prefactors, 30)
    assert np.all(np.asarray(exact.solver_succeeded))
    ode = gh.impact_series(experiment, prefactors, 30,
                           options=gh.SolverOptions(adaptive=True, rtol=1e-12, atol=1e-14))
    np.testing.assert_allclose(exact.depth, ode.depth, rtol=0, atol=atol)


@pytest.mark.parametrize("kv", [1e-3, 1e-4, 1e-6])
def test_weaker_drag_is_reported_not_silently_wrong(kv):
    """K_v <= 1e-3: the closed form's terms are 1e11 times their sum or more, and its
    root was micrometres to centimetres off (9 % of the depth at K_v = 1e-4) while it
    reported success. Now such a blow is flagged, the eager call raises, and the
    quadrature solver (no cancellation) matches diffrax there."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(kv, 15.0)
    flagged = gh.closed_form_series(experiment, prefactors, 30, check=False)
    assert not bool(flagged.valid)
    with pytest.raises(RuntimeError, match="quadrature"):
        gh.closed_form_series(experiment, prefactors, 30)
    ode = gh.impact_series(experiment, prefactors, 30,
                           options=gh.SolverOptions(adaptive=True, rtol=1e-12, atol=1e-14))
    quad = gh.impact_series(experiment, prefactors, 30, method="quadrature")
    np.testing.assert_allclose(quad.depth, ode.depth, rtol=0, atol=TOLERANCE)
