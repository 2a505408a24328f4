"""The batch axis sharded over 4 (forced) CPU devices gives the same depths."""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import jax, numpy as np
    import granular_hammer as gh
    gh.enable_float64()
    from granular_hammer.physics.sharding import sharded_campaign_series
    assert len(jax.devices()) == 4, jax.devices()
    rng = np.random.default_rng(0)
    n = 10  # not a multiple of 4: exercises the padding
    experiments = gh.Experiment(rng.uniform(0.016, 0.05, n), rng.uniform(0.06, 0.46, n),
                                np.full(n, 0.209), rng.uniform(0.05, 0.5, n),
                                np.full(n, 1550.0), np.where(np.arange(n) < 3, 0.08, np.inf))
    prefactors = gh.Prefactors(rng.uniform(4, 8, n), rng.uniform(10, 20, n), np.full(n, 0.02))
    confined = np.arange(n) < 3
    factors = np.exp(0.1 * rng.standard_normal((n, 30)))
    for method in ("closed_form", "diffrax"):
        plain = gh.campaign_series(experiments, prefactors, 30, confined, method=method,
                                   increment_factors=factors)
        sharded = sharded_campaign_series(experiments, prefactors, 30, confined, method=method,
                                          increment_factors=factors)
        assert sharded.depth.shape == (n, 30)
        np.testing.assert_allclose(np.asarray(sharded.depth), np.asarray(plain.depth),
                                   rtol=1e-13, atol=0)
        assert np.asarray(sharded.valid).all()
    print("devices used:", len(sharded.depth.sharding.device_set))
""")


def _on_four_cpu_devices(script: str) -> str:
    """Run ``script`` in a new interpreter with 4 forced CPU devices; its stdout."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu")
    result = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def test_sharded_campaign_matches_single_device():
    out = _on_four_cpu_devices(SCRIPT)
    assert "devices used: 4" in out, out


# A 3-experiment x 12-blow problem, built in each subprocess below.
TINY_PROBLEM = textwrap.dedent("""
    import jax, numpy as np
    import granular_hammer as gh
    from granular_hammer import inference
    from granular_hammer.data.replica import replica_experiments
    from granular_hammer.data.synthetic import simulate_dataset
    assert len(jax.devices()) == 4, jax.devices()
    table = replica_experiments().iloc[:3]
    data = simulate_dataset(table, 6.0, 15.0, n_impacts=12, noise_m=3e-4, seed=0,
                            solver="closed_form")
    problem = inference.prepare(data)
""")

PREDICTIVE = TINY_PROBLEM + textwrap.dedent("""
    rng = np.random.default_rng(1)
    n_exp = len(problem.experiment_ids)
    samples = {"K_v_experiment": rng.uniform(5, 7, (2, 7, n_exp)),
               "K_z_experiment": rng.uniform(13, 17, (2, 7, n_exp)),
               "lambda_experiment_m": np.full((2, 7, n_exp), 0.02),
               "sigma_m": rng.uniform(2e-4, 4e-4, (2, 7)),
               "increment_scatter": rng.uniform(0.0, 0.1, (2, 7))}
    # 14 draws in chunks of 8 over 4 devices: padding and the split both exercised.
    # (Rounding differs in the last bits with the width of the vectorised batch.)
    from granular_hammer.inference import posterior
    pred, ll = posterior._process_noise_draws(samples, problem, np.random.default_rng(2),
                                              chunk=6)
    rng = np.random.default_rng(2)
    flat = {k: v.reshape((14,) + v.shape[2:]) for k, v in samples.items()}
    one = jax.jit(jax.vmap(posterior._one_predictive_draw, in_axes=(None, 0, 0, 0)))
    for start in range(0, 14, 8):
        index = np.minimum(np.arange(start, start + 8), 13)
        draw = {k: flat[k][index] for k in posterior._draw_names(problem)}
        args = [rng.standard_normal((8, n_exp, 12)) for _ in range(2)]
        p, l = one(problem, draw, *args)
        m = min(start + 8, 14) - start
        np.testing.assert_allclose(pred.reshape(14, n_exp, 12)[start:start + m],
                                   np.asarray(p)[:m], rtol=1e-11)
        np.testing.assert_allclose(ll.reshape(14, n_exp, 12)[start:start + m],
                                   np.asarray(l)[:m], rtol=1e-11)
    print("ok")
""")


def test_predictive_draws_split_over_devices_match_one_device():
    out = _on_four_cpu_devices(PREDICTIVE)
    assert "ok" in out, out


CHAINS = TINY_PROBLEM + textwrap.dedent("""
    draws = {}
    for method in ("parallel", "vectorized"):
        settings = inference.InferenceSettings(chains=4, warmup=40, draws=40,
                                               hierarchical=False, progress_bar=False,
                                               chain_method=method)
        assert inference.effective_chain_method(settings) == method
        fit = inference.run_mcmc(problem, settings)
        assert fit.chain_method == method
        draws[method] = np.asarray(fit.samples["K_v"])
    assert draws["parallel"].shape == (4, 40)
    # The same chains: batched (vmap) and per-device (pmap) programs sum the whitening's
    # matrix-vector products in different orders; NUTS amplifies those last-bit
    # differences over 80 iterations, to ~1e-5 on the earlier sessions' machine and to
    # 4e-3 on an AVX2 one (AMD EPYC). Independent chains differ by the posterior's width.
    np.testing.assert_allclose(draws["parallel"], draws["vectorized"], rtol=2e-2)
    for other in (1, 2, 3):  # which the tolerance tells apart from the same chain
        assert np.max(np.abs(draws["vectorized"][other] / draws["vectorized"][0] - 1)) > 0.1
    print("ok")
""")


def test_parallel_chains_match_vectorised_chains():
    """The default chain method (one device per chain) samples what the vectorised
    one does; the single-device test process only ever exercises the fallback."""
    out = _on_four_cpu_devices(CHAINS)
    assert "ok" in out, out
