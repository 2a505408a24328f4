"""The friction-law table: each entry's closed-form pieces against its own force law,
and the per-experiment selection under vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

import granular_hammer as gh
from granular_hammer.law_table import neutral_values
from granular_hammer.physics import laws

ENTRIES = [law for law in laws.LAWS]
CLOSED = [law for law in ENTRIES if law.closed_form]
LAM, D = 0.02, 0.033
P = {**neutral_values(), "n": 1.6}  # the law parameters a law function reads


@pytest.mark.parametrize("law", CLOSED, ids=[law.name for law in CLOSED])
def test_particular_solution_solves_the_law_s_equation(law):
    """u_p of the table satisfies du/dz = -a u - b f(z) (f the law's shape), to rounding."""
    a, b = 12.0, 3.0e3
    for z in (0.03, 0.07, 0.12):
        u, du = jax.jvp(lambda x: law.particular(x, b, a, LAM, P, D), (z,), (1.0,))
        residual = du + a * u + b * law.shape(z, LAM, P, D)
        assert abs(float(residual)) < 1e-9 * b * float(law.shape(z, LAM, P, D)), law.name


@pytest.mark.parametrize("law", ENTRIES, ids=[law.name for law in ENTRIES])
def test_friction_only_depth_absorbs_the_work(law):
    """int_start^z f dz = work at z = friction_only(start, work) (adaptive quadrature)."""
    for start, work in ((0.05, 1e-5), (0.1, 3e-4), (0.0, 2e-5)):
        end = float(law.friction_only(start, work, LAM, P, D))
        integral, _ = quad(lambda z: float(law.shape(z, LAM, P, D)), start, end, epsabs=0,
                           epsrel=1e-12)
        np.testing.assert_allclose(integral, work, rtol=1e-9, err_msg=law.name)


def test_power_law_at_n_2_is_the_lateral_law():
    """Integrated with diffrax, the power law at n = 2 gives the lateral closed form."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    power = gh.impact_series(experiment, gh.Prefactors(6.0, 15.0, n=2.0), 60,
                             laws.POWER.index)
    exact = gh.closed_form_series(experiment, gh.Prefactors(6.0, 15.0), 60, laws.LATERAL.index)
    assert float(jnp.max(jnp.abs(power.depth - exact.depth))) < 1e-9


@pytest.mark.parametrize("n", [1.3, 2.6])
def test_power_law_without_drag_is_its_friction_only_oracle(n):
    """K_v -> 0: z_N^(n+1) = z_0^(n+1) + (n+1) N m v_i^2 d^(n-2) / (2 K_z rho g d)."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(1e-7, 15.0, n=n)
    ode = gh.impact_series(experiment, prefactors, 40, laws.POWER.index,
                           gh.SolverOptions(adaptive=True, rtol=1e-11, atol=1e-13))
    oracle = gh.physics.closed_form.friction_only_depths(experiment, prefactors, 40,
                                                         laws.POWER.index)
    np.testing.assert_allclose(ode.depth, oracle, rtol=2e-6)


def test_analytic_slope_matches_the_ode_differentiated():
    """dz_N/dz_{N-1} from the equation (slope_at_rest) against jax.jvp of the diffrax
    blow, for the power law (no closed form) and the weight included."""
    from granular_hammer.physics.closed_form import slope_at_rest
    from granular_hammer.physics.ode import forward_mode_options, one_impact_solver

    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(6.0, 15.0, K_p=2.0, n=1.7)
    options = forward_mode_options(gh.SolverOptions(adaptive=True, rtol=1e-12, atol=1e-14))
    one = one_impact_solver("diffrax", options)
    for start, weight in ((0.05, 0.0), (0.09, 1.0)):
        (rest, _), (slope, _) = jax.jvp(
            lambda z, w=weight: one(z, experiment, prefactors, laws.POWER.index, w), (start,),
            (1.0,))
        analytic = slope_at_rest(rest, start, experiment, prefactors, laws.POWER.index, weight)
        np.testing.assert_allclose(float(analytic), float(slope), rtol=1e-7)


def test_selection_by_index_under_vmap_matches_each_law():
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, container_diameter=0.09)
    prefactors = gh.Prefactors(6.0, 15.0, 0.025)
    index = jnp.array([law.index for law in laws.LAWS])
    force = jax.vmap(lambda k: laws.quasi_static_resistance(0.08, experiment, prefactors, k))
    together = np.asarray(force(index))
    for law in laws.LAWS:
        alone = float(laws.quasi_static_resistance(0.08, experiment, prefactors, law.index))
        assert together[law.index] == alone
        assert laws.law_index(law.name) == law.index
    with pytest.raises(ValueError, match="unknown friction law"):
        laws.law_index("cubic")


def test_a_law_choice_evaluates_only_its_laws_and_selects_the_same(monkeypatch):
    """A LawChoice over the laws that occur gives what the all-laws selection gives
    (force and the filter's likelihood, a mixed lateral + Janssen campaign and a
    one-law one), and does not evaluate the laws left out."""
    from granular_hammer.inference.kalman import SeriesParameters
    from granular_hammer.inference.likelihood import campaign_log_likelihood

    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, container_diameter=0.09)
    prefactors = gh.Prefactors(6.0, 15.0, 0.025)
    index = jnp.array([laws.LATERAL.index, laws.JANSSEN.index, laws.LATERAL.index])
    force = jax.vmap(lambda k: laws.quasi_static_resistance(0.08, experiment, prefactors, k))
    choice = laws.law_choice(np.asarray(index))
    assert choice.used == (laws.LATERAL.index, laws.JANSSEN.index)
    by_choice = jax.vmap(lambda k: laws.quasi_static_resistance(
        0.08, experiment, prefactors, laws.LawChoice(k, choice.used)))(index)
    np.testing.assert_array_equal(np.asarray(by_choice), np.asarray(force(index)))
    # a law left out of ``used`` is not evaluated (here it would raise)
    def broken(*args):
        raise AssertionError("evaluated a law that cannot occur")

    monkeypatch.setattr(laws, "LAWS", tuple(
        entry if entry is laws.LATERAL else entry._replace(particular=broken)
        for entry in laws.LAWS))
    lateral = laws.LawChoice(jnp.asarray(0), (laws.LATERAL.index,))
    assert float(laws.by_law(lateral, "particular", 0.05, 3e3, 12.0, LAM, P, D)) == float(
        laws.LATERAL.particular(0.05, 3e3, 12.0, LAM, P, D))
    with pytest.raises(AssertionError, match="cannot occur"):
        laws.by_law(jnp.asarray(0), "particular", 0.05, 3e3, 12.0, LAM, P, D)
    monkeypatch.undo()

    n, blows = 3, 25
    batch = jax.tree.map(lambda x: jnp.full((n,), x), experiment)
    rng = np.random.default_rng(0)
    depth = jnp.asarray(0.04 + 0.002 * np.arange(1, blows + 1)[None, :] ** 0.5
                        + 1e-4 * rng.standard_normal((n, blows)))
    mask = jnp.ones((n, blows), bool)
    params = SeriesParameters(jnp.full(n, 6.0), jnp.full(n, 15.0), jnp.full(n, 0.025),
                              jnp.full(n, 3e-4), jnp.full(n, 0.05), {"n": jnp.full(n, 2.3)})
    power = jnp.full(n, laws.POWER.index)
    for law, method in ((index, "closed_form"), (jnp.zeros(n, int), "closed_form"),
                        (power, "quadrature")):
        every = campaign_log_likelihood(params, batch, depth, mask, law, method)
        chosen = campaign_log_likelihood(params, batch, depth, mask,
                                         laws.law_choice(np.asarray(law)), method)
        assert np.all(np.isfinite(np.asarray(every))), method
        np.testing.assert_allclose(np.asarray(chosen), np.asarray(every), rtol=1e-12)


@pytest.mark.parametrize("law, exponent, tip", [(laws.POWER, 1.5, 0.0), (laws.POWER, 2.7, 3.0),
                                               (laws.POWER, 6.0, 0.0),  # the DEM's n
                                               (laws.JANSSEN, 2.0, 0.0),
                                               (laws.LATERAL_TIP, 2.0, 4.0)],
                         ids=["power1.5", "power2.7+tip", "power6", "janssen", "lateral+tip"])
@pytest.mark.parametrize("weight", [False, True])
def test_quadrature_solver_matches_the_adaptive_ode(law, exponent, tip, weight):
    """The integral-form solution (32-point Gauss-Legendre, method="quadrature")
    against diffrax at rtol 1e-12, over 60 blows, weight on and off, and its
    derivatives (implicit JVP) against the ODE differentiated in forward mode."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0, container_diameter=0.09)
    prefactors = gh.Prefactors(6.0, 15.0, 0.03, K_p=tip, n=exponent)
    adaptive = gh.SolverOptions(adaptive=True, rtol=1e-12, atol=1e-14)
    quad_series = gh.impact_series(experiment, prefactors, 60, law.index, method="quadrature",
                                   include_weight=weight)
    ode_series = gh.impact_series(experiment, prefactors, 60, law.index, adaptive,
                                  include_weight=weight)
    np.testing.assert_allclose(quad_series.depth, ode_series.depth, rtol=0, atol=1e-10)

    from granular_hammer.physics.ode import forward_mode_options, one_impact_solver

    def depth(kv, kz, method, options=gh.SolverOptions()):
        one = one_impact_solver(method, options)
        p = gh.Prefactors(kv, kz, 0.03, K_p=tip, n=exponent)
        return one(0.06, experiment, p, law.index, 1.0 if weight else 0.0)[0]

    for argnum in (0, 1):
        tangent = (1.0, 0.0) if argnum == 0 else (0.0, 1.0)
        _, by_quad = jax.jvp(lambda a, b: depth(a, b, "quadrature"), (6.0, 15.0), tangent)
        _, by_ode = jax.jvp(lambda a, b: depth(a, b, "diffrax", forward_mode_options(adaptive)),
                            (6.0, 15.0), tangent)
        np.testing.assert_allclose(float(by_quad), float(by_ode), rtol=1e-7)


@pytest.mark.parametrize("beta", [0.5, -0.3])
def test_hardening_law_without_drag_is_its_friction_only_oracle(beta):
    """K_v -> 0 with blow k meeting k^beta times the lateral friction:
    z_N^3 = z_0^3 + 3 (m v_i^2 / (2 K_z rho g d)) sum_{k <= N} k^(-beta), written out
    here, against diffrax at rtol 1e-11."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    prefactors = gh.Prefactors(1e-7, 15.0, beta=beta)
    ode = gh.impact_series(experiment, prefactors, 40, laws.LATERAL_HARDENING.index,
                           gh.SolverOptions(adaptive=True, rtol=1e-11, atol=1e-13))
    work = (0.5 * float(experiment.total_mass) * float(experiment.impact_velocity) ** 2
            / (15.0 * 1550.0 * gh.GRAVITY * 0.033))
    blows = np.arange(1, 41)
    oracle = np.cbrt(0.05**3 + 3.0 * work * np.cumsum(blows ** -beta))
    np.testing.assert_allclose(ode.depth, oracle, rtol=2e-6)
    np.testing.assert_allclose(gh.physics.closed_form.friction_only_depths(
        experiment, prefactors, 40, laws.LATERAL_HARDENING.index), oracle, rtol=1e-12)


@pytest.mark.parametrize("weight", [False, True])
def test_hardening_law_closed_form_matches_diffrax_and_is_lateral_at_beta_0(weight):
    """With drag: the closed form blow by blow against diffrax (rtol 1e-12) at
    beta = 0.4; at beta = 0 the law is the lateral law bit for bit, and the history
    exponent is read only by this law."""
    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    index = laws.LATERAL_HARDENING.index
    hard = gh.Prefactors(6.0, 15.0, beta=0.4)
    exact = gh.closed_form_series(experiment, hard, 60, index, include_weight=weight)
    ode = gh.impact_series(experiment, hard, 60, index,
                           gh.SolverOptions(adaptive=True, rtol=1e-12, atol=1e-14),
                           include_weight=weight)
    np.testing.assert_allclose(exact.depth, ode.depth, rtol=0, atol=1e-10)
    lateral = gh.closed_form_series(experiment, gh.Prefactors(6.0, 15.0), 60,
                                    laws.LATERAL.index, include_weight=weight)
    assert float(lateral.depth[0]) == float(exact.depth[0])  # 1^beta = 1
    assert float(jnp.min(lateral.depth[1:] - exact.depth[1:])) > 0  # harder: shallower
    at_zero = gh.closed_form_series(experiment, gh.Prefactors(6.0, 15.0, beta=0.0), 60,
                                    index, include_weight=weight)
    assert np.array_equal(np.asarray(at_zero.depth), np.asarray(lateral.depth))
    ignored = gh.closed_form_series(experiment, hard, 60, laws.LATERAL.index,
                                    include_weight=weight)
    assert np.array_equal(np.asarray(ignored.depth), np.asarray(lateral.depth))


def test_filter_follows_the_hardening_series_and_its_beta_gradient_is_exact():
    """The Kalman filter's per-blow map is the series' (closed form in the filter,
    diffrax in the series): fed the exact series with no scatter, every innovation is
    zero. Its gradient in beta (forward-mode Jacobian behind a custom VJP) against
    central finite differences."""
    from granular_hammer.inference.kalman import SeriesParameters
    from granular_hammer.inference.likelihood import campaign_log_likelihood

    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    index = laws.LATERAL_HARDENING.index
    series = gh.impact_series(experiment, gh.Prefactors(6.0, 15.0, beta=0.6), 30, index,
                              gh.SolverOptions(adaptive=True, rtol=1e-12, atol=1e-14))
    batch = jax.tree.map(lambda x: jnp.full((1,), x), experiment)
    depth, mask = series.depth[None, :], jnp.ones((1, 30), bool)
    sigma = 1e-4

    def log_lik(beta, scatter=0.0):
        params = SeriesParameters(jnp.full(1, 6.0), jnp.full(1, 15.0), None,
                                  jnp.full(1, sigma), jnp.full(1, scatter),
                                  {"beta": jnp.full(1, beta)})
        return campaign_log_likelihood(params, batch, depth, mask, jnp.full(1, index))[0]

    perfect = -0.5 * 30 * np.log(2 * np.pi * sigma**2)
    np.testing.assert_allclose(float(log_lik(0.6)), perfect, rtol=0, atol=1e-6)
    assert float(log_lik(0.5)) < perfect - 100.0
    grad = float(jax.grad(log_lik)(0.55, 0.05))
    h = 1e-6
    numeric = (float(log_lik(0.55 + h, 0.05)) - float(log_lik(0.55 - h, 0.05))) / (2 * h)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5)


def test_power_hardening_at_n_2_is_lateral_hardening_and_the_model_infers_both(monkeypatch):
    """power+hardening (quadrature) at n = 2 against lateral+hardening (closed form);
    the campaign model of a power+hardening problem samples both n and beta and gives
    them to the open beds only (the tubes keep n = 2, beta = 0)."""
    import numpyro

    from granular_hammer.data.replica import replica_experiments
    from granular_hammer.data.synthetic import simulate_dataset
    from granular_hammer.inference.model import campaign_model
    from granular_hammer.inference.problem import prepare

    experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
    both = gh.Prefactors(6.0, 15.0, n=2.0, beta=0.3)
    power = gh.impact_series(experiment, both, 40, laws.POWER_HARDENING.index,
                             method="quadrature")
    lateral = gh.closed_form_series(experiment, both, 40, laws.LATERAL_HARDENING.index)
    np.testing.assert_allclose(power.depth, lateral.depth, rtol=0, atol=1e-10)

    table = replica_experiments()
    table = table[table["experiment_id"].isin(["fig2a_h100", "fig4_dD40"])].reset_index(
        drop=True)
    problem = prepare(simulate_dataset(table, 6.0, 15.0, janssen_length=[np.nan, 0.01],
                                       n_impacts=5, solver="closed_form"),
                      law="power+hardening")
    assert problem.law_parameters == ("n", "beta") and problem.solver == "quadrature"
    trace = numpyro.handlers.trace(numpyro.handlers.seed(campaign_model, 0)).get_trace(
        problem, noise="process", likelihood=False)
    assert {"n", "beta"} <= set(trace)
    captured = {}

    def spy(params, *args, **kwargs):
        captured["params"] = params
        return jnp.zeros(2)

    import granular_hammer.inference.model as model_module

    monkeypatch.setattr(model_module, "campaign_log_likelihood", spy)
    numpyro.handlers.seed(campaign_model, 0)(problem, noise="process")
    params = captured["params"]
    open_, tube = np.asarray(problem.law) == laws.POWER_HARDENING.index, problem.confined
    assert open_[0] and tube[1]
    values = params.law_parameters
    assert float(values["n"][1]) == 2.0 and float(values["beta"][1]) == 0.0
    assert float(values["n"][0]) != 2.0 and float(values["beta"][0]) != 0.0


def test_law_parameters_give_each_law_its_own_and_the_rest_the_neutral_value():
    """What the model, the predictive draws, compare and design give each experiment:
    K_p only to lateral+tip, n only to the power laws, beta only to the +hardening
    laws; elsewhere the values at which a law is the paper's (0, 2, 0)."""
    index = np.array([entry.index for entry in laws.LAWS])
    draws = jnp.array([[1.5], [3.0]])  # two draws, broadcast against the laws
    given = {"K_p": 7.0 * draws, "n": draws, "beta": -draws}
    out = laws.owned_values(index, given)
    neutral = {"K_p": 0.0, "n": 2.0, "beta": 0.0}
    for name, value in out.items():
        assert value.shape == (2, index.size)
        for k, entry in enumerate(laws.LAWS):
            np.testing.assert_array_equal(
                value[:, k], given[name][:, 0] if entry.owns(name) else neutral[name])
    assert [entry.name for entry in laws.LAWS if entry.owns("K_p")] == ["lateral+tip"]
    assert set(laws.owned_values(index, {"K_p": None, "n": 2.5, "beta": None})) == {"n"}
    # the physics reads the tip under every law (a term of every resistance), the
    # others only under a law that owns them
    read = laws.law_values(index, {"K_p": 7.0, "n": 3.0, "beta": 0.5})
    np.testing.assert_array_equal(read["K_p"], 7.0)
    np.testing.assert_array_equal(read["n"], [3.0 if e.owns("n") else 2.0 for e in laws.LAWS])
