"""plan with the extended drag laws: the fit's law and its parameter drive the worlds."""

import numpy as np
import pytest
import xarray as xr

from granular_hammer.analysis.plan import Setup, impacts_to_reach, posterior_worlds


def _posterior(**extra):
    rng = np.random.default_rng(0)
    values = {"K_v": 6.0 + 0.1 * rng.standard_normal((2, 20)),
              "K_z": 15.0 + 0.1 * rng.standard_normal((2, 20)),
              "increment_scatter": np.full((2, 20), 0.0), **extra}
    data = xr.Dataset({k: (("chain", "draw"), v) for k, v in values.items()})
    data.attrs["open_law"] = "power" if "n" in extra else "lateral"
    return data


def test_a_power_fit_plans_with_its_exponent_and_a_steeper_law_takes_more_blows():
    setup = Setup(0.033, 0.21, 0.209, 0.255, 1550.0)
    lateral = posterior_worlds(_posterior(), setup, n_draws=20)
    steep = posterior_worlds(_posterior(n=np.full((2, 20), 2.4)), setup, n_draws=20)
    assert steep.open_law == "power" and np.all(steep.law_parameters["n"] == 2.4)
    at_two = posterior_worlds(_posterior(n=np.full((2, 20), 2.0)), setup, n_draws=20)
    base = impacts_to_reach(setup, lateral, 0.12, max_impacts=400)
    same = impacts_to_reach(setup, at_two, 0.12, max_impacts=400)
    np.testing.assert_array_equal(base, same)  # n = 2 is the lateral law (diffrax vs closed)
    # friction grows faster with depth beyond z = d: more blows to reach 12 cm
    assert np.all(impacts_to_reach(setup, steep, 0.12, max_impacts=400) > base)


def test_a_law_whose_parameter_the_fit_lacks_is_refused():
    setup = Setup(0.033, 0.21, 0.209, 0.255, 1550.0)
    with pytest.raises(ValueError, match="needs n"):
        posterior_worlds(_posterior(), setup, n_draws=10, law="power")


def test_a_hardening_fit_plans_with_its_beta_and_a_hardening_bed_takes_more_blows():
    setup = Setup(0.033, 0.21, 0.209, 0.255, 1550.0)
    lateral = posterior_worlds(_posterior(), setup, n_draws=20)
    posterior = _posterior(beta=np.full((2, 20), 0.3))
    posterior.attrs["open_law"] = "lateral+hardening"
    hard = posterior_worlds(posterior, setup, n_draws=20)
    assert hard.open_law == "lateral+hardening" and np.all(hard.law_parameters["beta"] == 0.3)
    flat = posterior_worlds(_posterior(beta=np.full((2, 20), 0.0)), setup, n_draws=20,
                            law="lateral+hardening")
    base = impacts_to_reach(setup, lateral, 0.12, max_impacts=400)
    np.testing.assert_array_equal(base, impacts_to_reach(setup, flat, 0.12, max_impacts=400))
    assert np.all(impacts_to_reach(setup, hard, 0.12, max_impacts=400) > base)
    with pytest.raises(ValueError, match="needs beta"):
        posterior_worlds(_posterior(), setup, n_draws=10, law="lateral+hardening")
