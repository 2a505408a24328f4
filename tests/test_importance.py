"""The importance path (issue 38.2): importance sampling at the Laplace approximation,
accepted only when PSIS's k-hat and the ESS hold, equal to NUTS within its error,
symmetric under the model's exact sign flips, and falling back to NUTS otherwise."""

from dataclasses import replace

import numpy as np
import pytest

from granular_hammer.data.replica import replica_experiments
from granular_hammer.data.synthetic import simulate_dataset
from granular_hammer.inference import importance, proposals
from granular_hammer.inference.fit import InferenceSettings, infer

FAST = InferenceSettings(chains=2, progress_bar=False, chain_method="vectorized")


def _data(n_series=6, blows=60, noise=2e-4, scatter=0.05, seed=1):
    table = replica_experiments()
    table = table[table["container_diameter_m"].isna()].iloc[:n_series].reset_index(drop=True)
    return simulate_dataset(table, 6.0, 15.0, n_impacts=blows, noise_m=noise,
                            increment_scatter=scatter, seed=seed, solver="closed_form")


def test_weighted_ess_of_equal_and_of_one_dominant_weight():
    rng = np.random.default_rng(0)
    h = rng.standard_normal(1000)
    assert importance.weighted_ess(h, np.full(1000, 1e-3)) == pytest.approx(1000, rel=1e-9)
    w = np.full(1000, 1e-9)
    w[3] = 1.0
    assert importance.weighted_ess(h, w / w.sum()) < 1.01


def test_fold_turns_mirror_modes_to_one_side_and_leaves_one_mode_at_zero():
    """A signed scale (coordinate 1) flipped together with coordinate 0: draws of a mode
    at 3 sd are turned to its side (the weighted mean then recovers it), while draws of
    a mode at 0 are left as drawn (a standard normal stays one, not a half-normal), and
    the lead of the flip is the scale, not the group's first coordinate."""
    rng = np.random.default_rng(0)
    flips = np.array([[-1.0, -1.0, 1.0]])
    x = rng.standard_normal((4000, 3))
    x *= np.where(rng.random((4000, 1)) < 0.5, flips, 1.0)  # both mirror images
    cov = np.eye(3)
    assert np.array_equal(importance.fold(x, np.zeros(3), cov, flips, [1]), x)
    away = x + np.array([0.0, 3.0, 0.0])
    away *= np.where(rng.random((4000, 1)) < 0.5, flips, 1.0)
    folded = importance.fold(away, np.array([0.0, 3.0, 0.0]), cov, flips, [1])
    assert np.all(folded[:, 1] > 0)
    assert abs(np.mean(folded[:, 1]) - 3.0) < 0.1
    assert abs(np.mean(folded[:, 0])) < 0.1  # the other member: not forced to one sign
    np.testing.assert_array_equal(folded[:, 2], away[:, 2])


def test_the_split_proposal_draws_from_its_own_density():
    """The split proposal's draws follow the density it reports: the scale coordinate
    a Student-t of NU_SCALE degrees of freedom at its sd (Kolmogorov-Smirnov), the rest
    its conditional t around the regression line (scipy's multivariate_t), and the
    reported log density, normalised, equal to the sum of those two."""
    from scipy import stats

    rng = np.random.default_rng(3)
    a = rng.standard_normal((4, 4))
    cov = a @ a.T + 0.5 * np.eye(4)
    mean = np.array([0.3, -1.0, 2.0, 0.5])
    q = proposals.SplitProposal.of(mean, cov, [2])
    y = q.draw(rng, 20000)
    h = (y[:, 2] - mean[2]) / np.sqrt(cov[2, 2])
    assert stats.kstest(h, stats.t(proposals.NU_SCALE).cdf).pvalue > 1e-3
    rest = [0, 1, 3]
    slope = cov[np.ix_(rest, [2])] / cov[2, 2]
    conditional = cov[np.ix_(rest, rest)] - slope @ cov[np.ix_([2], rest)]
    centre = mean[rest] + (y[:, [2]] - mean[2]) @ slope.T
    whitened = np.linalg.solve(np.linalg.cholesky(conditional), (y[:, rest] - centre).T).T
    radius = np.sum(whitened**2, axis=1) / 3  # F(3, NU) for a t with NU degrees of freedom
    assert stats.kstest(radius, stats.f(3, proposals.NU).cdf).pvalue > 1e-3
    reference = (stats.t(proposals.NU_SCALE, mean[2], np.sqrt(cov[2, 2])).logpdf(y[:, 2])
                 + stats.multivariate_t(np.zeros(3), conditional, df=proposals.NU).logpdf(
                     y[:, rest] - centre))
    np.testing.assert_allclose(q.log_density(y), reference, atol=1e-9)


def test_the_symmetrised_t_is_normalised_and_averages_the_flips():
    """The plain proposal's density is scipy's multivariate t, and symmetrised it is the
    average of the t and its mirror image, normalised (its draws' mean of a density
    over it, integrated by importance, is 1)."""
    from scipy import stats

    rng = np.random.default_rng(5)
    mean, cov = np.array([1.5, -0.2, 0.4]), np.array([[1.0, 0.3, 0.0], [0.3, 0.8, 0.1],
                                                       [0.0, 0.1, 0.5]])
    t = proposals.StudentT.of(mean, cov)
    y = t.draw(rng, 4000)
    reference = stats.multivariate_t(mean, cov, df=proposals.NU)
    np.testing.assert_allclose(t.log_density(y), reference.logpdf(y), atol=1e-9)
    flips = np.array([[-1.0, -1.0, 1.0]])
    q = proposals.Symmetrised(t, flips)
    mirrored = 0.5 * (reference.pdf(y) + reference.pdf(y * flips[0]))
    np.testing.assert_allclose(q.log_density(y), np.log(mirrored), atol=1e-9)
    z = q.draw(rng, 200_000)
    target = stats.multivariate_normal(np.zeros(3), np.eye(3)).logpdf(z)
    assert np.mean(np.exp(target - q.log_density(z))) == pytest.approx(1.0, abs=0.02)
    assert abs(np.mean(np.sign(z[:, 0]))) < 0.02  # each draw flipped with probability 1/2


def test_the_sign_flips_are_exact_symmetries_of_the_potential():
    """Every flip group leaves the model's potential unchanged, to rounding, at points
    around the mode (data-centred hierarchy: both spreads with their eps_K column, and
    the increment scatter)."""
    from granular_hammer.inference.hierarchy import no_pooling
    from granular_hammer.inference.model import Priors
    from granular_hammer.inference.potential import potential
    from granular_hammer.inference.problem import prepare
    from granular_hammer.inference.settings import model_of

    settings = replace(FAST, hierarchy="data-centred")
    problem, _ = no_pooling(prepare(_data(n_series=4, blows=30)), settings, Priors())
    pot = potential(model_of(settings, Priors(), problem), problem)
    flips = importance.sign_flips(pot, problem)
    assert flips.shape[0] == 3  # scatter, tau_K_v with eps_K[:, 0], tau_K_z with eps_K[:, 1]
    rng = np.random.default_rng(1)
    x0 = np.asarray(pot.start(problem))
    xs = x0 + 0.05 * rng.standard_normal((4, x0.size))
    before = importance.potential_energies(pot, problem, xs)
    for flip in flips:
        after = importance.potential_energies(pot, problem, xs * flip)
        np.testing.assert_allclose(after, before, rtol=1e-10, atol=1e-8)
    # and a flip of a spread alone (without its eps column) is not a symmetry
    alone = np.where(np.arange(x0.size) == np.flatnonzero(flips[1] < 0)[0], -1.0, 1.0)
    assert not np.allclose(importance.potential_energies(pot, problem, xs * alone), before)


def test_the_proposal_is_widened_along_the_scale_coordinates_only():
    """The slice of the posterior along each scale coordinate (the signed spreads and
    scatter) sets its proposal width where it is wider than the Laplace
    curvature says; every other coordinate, and every correlation, stays the Laplace
    one, and nothing is narrowed."""
    from granular_hammer.inference.hierarchy import no_pooling
    from granular_hammer.inference.mode import laplace_start
    from granular_hammer.inference.model import Priors
    from granular_hammer.inference.potential import potential
    from granular_hammer.inference.problem import prepare
    from granular_hammer.inference.settings import model_of

    settings = replace(FAST, hierarchy="data-centred")
    problem, separate = no_pooling(prepare(_data(n_series=4, blows=30, scatter=0.0)),
                                   settings, Priors())
    pot = potential(model_of(settings, Priors(), problem), problem)
    start = laplace_start(problem, settings, Priors(), separate)
    cov = np.asarray(start.covariance)
    wide = importance.widened(pot, problem, np.asarray(start.x), cov)
    scales = importance.scale_coordinates(pot, problem)
    names = {name for name, v in pot.unravel(np.arange(cov.shape[0], dtype=float)).items()
             if int(np.asarray(v).ravel()[0]) in scales}
    assert names == {"tau_K_v_signed", "tau_K_z_signed", "increment_scatter_signed"}
    ratio = np.sqrt(np.diag(wide) / np.diag(cov))
    others = np.setdiff1d(np.arange(cov.shape[0]), scales)
    np.testing.assert_allclose(ratio[others], 1.0, rtol=1e-12)
    assert np.all(ratio[scales] >= 1.0) and np.max(ratio[scales]) > 1.2, ratio[scales]
    correlation = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    np.testing.assert_allclose(wide / np.sqrt(np.outer(np.diag(wide), np.diag(wide))),
                               correlation, atol=1e-12)


@pytest.mark.slow
def test_the_conditional_proposal_draws_from_its_own_density():
    """The proposal that follows a signed scale (its rest's centre and covariance
    interpolated between points along it, growing as u^2 beyond the last) draws from
    the density it reports: on a grid over one scale and one rest coordinate, the
    reported density (normalised on the grid) gives the same box probabilities and
    moments of the rest, within |u| < 8, as 200,000 of its draws. And where its tables
    are zero it is the split proposal."""
    rng = np.random.default_rng(4)
    mean = np.array([0.0, 1.0])
    cov = np.array([[1.0, 0.3], [0.3, 0.5]])
    split = proposals.SplitProposal.of(mean, cov, [0])
    levels = np.array([[-3.0, -1.0, 0.0, 1.0, 3.0]])
    shift = np.array([[[0.8], [0.2], [0.0], [-0.1], [-0.6]]])
    change = np.array([[[[2.0]], [[0.3]], [[0.0]], [[0.5]], [[1.5]]]])
    q = proposals.ConditionalProposal.of(split, levels, shift, change)
    y = q.draw(rng, 200_000)
    u = (y[:, 0] - mean[0]) / split.heavy_sd[0]
    hs = np.linspace(-8, 8, 801) * split.heavy_sd[0]
    rs = np.linspace(-12, 14, 1301)
    grid = np.stack(np.broadcast_arrays(hs[:, None], rs[None, :]), axis=-1).reshape(-1, 2)
    density = np.exp(q.log_density(grid)).reshape(hs.size, rs.size)
    inside = np.abs(u) < 8
    mass = density.sum()
    for low, high in ((-8, -3), (-3, -1), (-1, 1), (1, 3), (3, 8)):
        rows = (hs / split.heavy_sd[0] >= low) & (hs / split.heavy_sd[0] < high)
        box = density[rows].sum() / mass
        drawn = np.mean((u >= low) & (u < high)) / np.mean(inside)
        assert box == pytest.approx(drawn, rel=0.03), (low, high)
        if low in (-3, 3):
            continue
        weights = density[rows].sum(axis=0)
        grid_mean = np.sum(weights * rs) / weights.sum()
        grid_sd = np.sqrt(np.sum(weights * (rs - grid_mean) ** 2) / weights.sum())
        in_box = (u >= low) & (u < high)
        assert np.mean(y[in_box, 1]) == pytest.approx(grid_mean, abs=0.03), (low, high)
        assert np.std(y[in_box, 1]) == pytest.approx(grid_sd, rel=0.03), (low, high)
    flat = proposals.ConditionalProposal.of(split, levels, 0 * shift, 0 * change)
    np.testing.assert_allclose(flat.log_density(y), split.log_density(y), atol=1e-9)


def test_four_clean_tubes_take_the_importance_path():
    """The confined regime of ``benchmarks/regimes.py`` (four tubes, d/D 0.30-0.40, no
    scatter), which fell back to NUTS before the population means were whitened
    and the proposal widened along the spreads: accepted at the defaults, the truth inside the 94 %
    intervals."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    from regimes import campaign

    _, summary, diagnostics, _ = infer(campaign(0.0, 0.0, confined=True),
                                       InferenceSettings(progress_bar=False))
    assert diagnostics.path == "importance" and diagnostics.ok, diagnostics.verdict()
    for name, truth in (("K_v", 4.5), ("K_z", 11.0), ("lambda/D", 0.25)):
        assert summary.loc[name, "hdi_3%"] <= truth <= summary.loc[name, "hdi_97%"], name


def test_the_importance_path_equals_a_long_nuts_run():
    """Means within 0.1 posterior sd and sds within 10 % of 4 x 1500 NUTS draws, on a
    6 x 60 campaign with 5 % increment scatter; the path and its figures are named."""
    data = _data()
    idata, summary, diagnostics, problem = infer(data, replace(FAST, chains=4))
    assert diagnostics.path == "importance" and diagnostics.ok, diagnostics.verdict()
    assert diagnostics.pareto_k < importance.PARETO_K_MAX
    assert idata.sample_stats.attrs["path"] == "importance"
    assert np.isnan(summary["r_hat"]).all()
    assert "importance sampling" in diagnostics.verdict()
    _, long, long_diag, _ = infer(data, replace(FAST, chains=4, sampler="nuts", warmup=500,
                                                draws=1500))
    assert long_diag.ok and long_diag.path == "nuts"
    for name in ("K_v", "K_z", "K_v/K_z", "increment_scatter", "sigma_m"):
        sd = long.loc[name, "sd"]
        assert abs(summary.loc[name, "mean"] - long.loc[name, "mean"]) < 0.1 * sd, name
        assert summary.loc[name, "sd"] == pytest.approx(sd, rel=0.10), name


def test_a_posterior_far_from_gaussian_falls_back_to_nuts():
    """Three series of four blows with 1 mm photo error: the hierarchy has no mode (a
    funnel), so there is no Laplace approximation to weigh; the fit uses NUTS and says
    why (skipped, or not accepted with the rejected round's k-hat and ESS)."""
    data = _data(n_series=3, blows=4, noise=1e-3, scatter=0.0, seed=3)
    _, _, diagnostics, problem = infer(data, FAST)
    assert diagnostics.path == "nuts"
    assert any(note.startswith(("importance sampling skipped", "importance sampling not "
                                "accepted")) for note in problem.notes), problem.notes


def test_a_round_that_fails_its_checks_is_not_accepted():
    """A proposal far too narrow (the Laplace covariance divided by 10^4) in a single
    round: the weights are dominated by a few draws and the round is rejected; the
    Laplace proposal with its rounds is accepted."""
    from granular_hammer.inference.mode import laplace_start
    from granular_hammer.inference.model import Priors
    from granular_hammer.inference.potential import potential
    from granular_hammer.inference.problem import prepare
    from granular_hammer.inference.settings import model_of

    settings = replace(FAST, hierarchical=False)
    problem = prepare(_data(n_series=3, blows=30))
    pot = potential(model_of(settings, Priors(), problem), problem)
    start = laplace_start(problem, settings)
    narrow = importance.importance_sample(pot, problem, np.asarray(start.x),
                                          np.asarray(start.covariance) * 1e-4, 0, 400.0,
                                          proposals=1000, rounds=1)
    assert not narrow.accepted and "k-hat" in narrow.why
    # at the Laplace approximation, with the rounds that move the proposal to the draws
    good = importance.importance_sample(pot, problem, np.asarray(start.x),
                                        np.asarray(start.covariance), 0, 400.0)
    assert good.accepted, good.why


def test_a_round_short_of_ess_only_draws_more_of_the_same_proposal():
    """k-hat passes but the ESS falls short: the next round draws more from the same
    proposal, pooled into one importance sample, as many as the ESS per draw says the
    target needs (x 1.25), at most three times the draws so far; a moved proposal that
    does worse per draw than the one before stops the rounds (on the replica: ESS 155
    of 4000 draws, then 21 of 8000 and 43 of 16000 moved; drawing more of the first
    passed with 472 of 16731)."""
    from granular_hammer.inference.mode import laplace_start
    from granular_hammer.inference.model import Priors
    from granular_hammer.inference.potential import potential
    from granular_hammer.inference.problem import prepare
    from granular_hammer.inference.settings import model_of

    settings = replace(FAST, hierarchical=False)
    problem = prepare(_data(n_series=3, blows=30))
    pot = potential(model_of(settings, Priors(), problem), problem)
    start = laplace_start(problem, settings)
    one = importance.importance_sample(pot, problem, np.asarray(start.x),
                                       np.asarray(start.covariance), 0, 1000.0,
                                       proposals=1000, rounds=1)
    assert one.pareto_k < importance.PARETO_K_MAX and one.min_ess < 1000
    more = importance.importance_sample(pot, problem, np.asarray(start.x),
                                        np.asarray(start.covariance), 0, 1000.0,
                                        proposals=1000, rounds=2)
    expected = min(int(np.ceil(1.25 * 1000 / (one.min_ess / 1000))), 3000)
    assert more.rounds == 2 and more.x.shape[0] == expected
    np.testing.assert_array_equal(more.x[:1000], one.x)  # the first round's draws kept
    assert more.min_ess > 1.5 * one.min_ess  # 3x the draws, more ESS (not in proportion)


def test_a_moved_proposal_that_does_worse_stops_the_rounds(monkeypatch):
    """Scripted rounds: ESS 0.1 of 200 at k-hat 0.6 (trusted weights, but the ESS
    would need more draws than one proposal may have: moved), then 0.01 of 400 after
    the move: stopped there, not a third round. A first round whose k-hat fails is no
    yardstick: ESS 100 then 20 at k-hat 0.8 goes on to a third round (four clean
    tubes, seed 1, went to NUTS by that comparison)."""
    from granular_hammer.inference.mode import laplace_start
    from granular_hammer.inference.model import Priors
    from granular_hammer.inference.potential import potential
    from granular_hammer.inference.problem import prepare
    from granular_hammer.inference.settings import model_of

    settings = replace(FAST, hierarchical=False)
    problem = prepare(_data(n_series=3, blows=30))
    pot = potential(model_of(settings, Priors(), problem), problem)
    start = laplace_start(problem, settings)

    def run(rounds):
        script, judged = iter(rounds), []

        def scripted(pot, problem, x, log_q, energy, mean, cov, flips, target, round_,
                     begin, k_max=importance.PARETO_K_MAX):
            k, ess = next(script)
            judged.append(x.shape[0])
            return importance.ImportanceResult(x, np.full(x.shape[0], 1 / x.shape[0]), k,
                                               {"K_v": ess}, energy, round_, 0.0,
                                               ess >= target and k < k_max, f"round {round_}",
                                               mean, cov)

        monkeypatch.setattr(importance, "_judge", scripted)
        result = importance.importance_sample(pot, problem, np.asarray(start.x),
                                              np.asarray(start.covariance), 0, 400.0,
                                              proposals=200)
        return judged, result

    judged, result = run([(0.6, 0.1), (0.8, 0.01), (0.1, 5000.0)])
    assert judged == [200, 400] and not result.accepted
    assert "did worse per draw" in result.why
    judged, result = run([(0.8, 100.0), (0.8, 20.0), (0.1, 5000.0)])
    assert judged == [200, 400, 800] and result.accepted


def test_sampler_nuts_forces_nuts_and_fixed_draws_mean_nuts():
    from granular_hammer.inference.mcmc import uses_importance

    assert uses_importance(InferenceSettings())
    assert not uses_importance(InferenceSettings(sampler="nuts"))
    assert not uses_importance(InferenceSettings(draws=500))
    assert uses_importance(InferenceSettings(draws=500, sampler="importance"))


def test_a_new_seed_compiles_nothing():
    """The compiled potential, its gradient, the batched energies and the constraining
    maps depend on the model and the data's shape, not on the seed: a second fit of the
    same data with another seed compiles no program (a new seed recompiled all of
    them, about 5 s of a 9 s fit; issue 38.5). The importance path and NUTS alike."""
    import jax

    data = _data()
    compiled = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, seconds, **_: compiled.append(event)
        if event == "/jax/core/compile/backend_compile_duration" else None)
    for sampler in ("importance", "nuts"):
        settings = replace(FAST, sampler=sampler, draws=100 if sampler == "nuts" else "auto",
                           retry_target_accept=None)
        assert infer(data, settings).diagnostics.path == sampler
        before = len(compiled)
        fit = infer(data, replace(settings, seed=1))
        assert fit.diagnostics.path == sampler
        assert len(compiled) == before, (sampler, len(compiled) - before)
