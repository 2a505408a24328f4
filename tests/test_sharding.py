"""The batch axis sharded over 4 (forced) CPU devices gives the same depths."""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import jax, numpy as np
    import granular_hammer as gh
    from granular_hammer.sharding import sharded_campaign_series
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


def test_sharded_campaign_matches_single_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu")
    result = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "devices used: 4" in result.stdout, result.stdout
