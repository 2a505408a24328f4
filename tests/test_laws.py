"""The friction-law table: each entry's closed-form pieces against its own force law,
and the per-experiment selection under vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

import granular_hammer as gh
from granular_hammer.physics import laws

ENTRIES = [law for law in laws.LAWS]


@pytest.mark.parametrize("law", ENTRIES, ids=[law.name for law in ENTRIES])
def test_particular_solution_solves_the_law_s_equation(law):
    """u_p of the table satisfies du/dz = -a u - b f(z) (f the law's shape), to rounding."""
    a, b, lam = 12.0, 3.0e3, 0.02
    for z in (0.03, 0.07, 0.12):
        u, du = jax.jvp(lambda x: law.particular(x, b, a, lam), (z,), (1.0,))
        residual = du + a * u + b * law.shape(z, lam)
        assert abs(float(residual)) < 1e-9 * b * float(law.shape(z, lam)), law.name


@pytest.mark.parametrize("law", ENTRIES, ids=[law.name for law in ENTRIES])
def test_friction_only_depth_absorbs_the_work(law):
    """int_start^z f dz = work at z = friction_only(start, work) (adaptive quadrature)."""
    lam = 0.02
    for start, work in ((0.05, 1e-5), (0.1, 3e-4)):
        end = float(law.friction_only(start, work, lam))
        integral, _ = quad(lambda z: float(law.shape(z, lam)), start, end, epsabs=0,
                           epsrel=1e-12)
        np.testing.assert_allclose(integral, work, rtol=1e-9, err_msg=law.name)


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
