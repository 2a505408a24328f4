import jax

jax.config.update("jax_enable_x64", True)

import itertools  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import granular_hammer as gh  # noqa: E402


def pytest_configure(config):
    """A fresh persistent compilation cache per session: fits of the same shape
    (numpyro recompiles its sampling loop for every run) load what an earlier test
    compiled, as the command line does across runs."""
    import os
    import tempfile

    from granular_hammer.compile_cache import ENV_VARIABLE, enable_compilation_cache

    if os.environ.get(ENV_VARIABLE, "").strip().lower() == "off":
        return
    enable_compilation_cache(tempfile.mkdtemp(prefix="granular-hammer-jax-cache-"))


def paper_corners(initial_depth=0.05):
    """The 16 corners of the paper's ranges: d 16-50 mm, m0 60-460 g, rho 570-4800, h 5-50 cm."""
    rows = list(itertools.product([0.016, 0.05], [0.06, 0.46], [570.0, 4800.0], [0.05, 0.5]))
    arr = np.array(rows)
    return gh.Experiment(
        impactor_diameter=arr[:, 0], impactor_mass=arr[:, 1],
        hammer_mass=np.full(len(arr), 0.209), drop_height=arr[:, 3], bulk_density=arr[:, 2],
        initial_depth=np.full(len(arr), initial_depth))


@pytest.fixture
def fig1b():
    """Fig. 1b of the paper: d 50 mm, m0 460 g, glass beads, h 25.5 cm."""
    return gh.Experiment(0.05, 0.46, 0.209, 0.255, 1550.0)


@pytest.fixture
def paper_prefactors():
    return gh.Prefactors(6.0, 15.0)
