"""The persistent compilation cache the command line switches on."""

import os
import subprocess
import sys

SNIPPET = """
import jax, jax.numpy as jnp
from granular_hammer.compile_cache import enable_compilation_cache
folder = enable_compilation_cache()
jax.jit(lambda x: jnp.sin(x) * 2.0)(jnp.ones(3)).block_until_ready()
print(folder)
"""


def _run(env_value, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["GRANULAR_HAMMER_JAX_CACHE"] = env_value
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    done = subprocess.run([sys.executable, "-c", SNIPPET], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


def test_cache_folder_receives_compiled_programs(tmp_path):
    folder = tmp_path / "cache"
    assert _run(str(folder), tmp_path) == str(folder)
    assert any(folder.iterdir())


def test_default_folder_under_xdg_cache_home(tmp_path):
    expected = tmp_path / "xdg" / "granular-hammer" / "jax"
    assert _run("", tmp_path) == str(expected)
    assert any(expected.iterdir())


def test_off_disables_the_cache(tmp_path):
    assert _run("off", tmp_path) == "None"
    assert not (tmp_path / "xdg").exists()


STORED = """
import sys
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from granular_hammer.compile_cache import enable_compilation_cache, stored_jit
enable_compilation_cache()
traced = []

def program(data, x):
    traced.append(1)  # runs only while JAX traces
    return {"value": jnp.sum(data["a"] * jnp.sin(x)), "grad": data["a"] * jnp.cos(x)}

f = stored_jit(program, "program", "tests.program")
out = f({"a": jnp.arange(3.0)}, jnp.ones(3))
out2 = f({"a": jnp.arange(3.0) + 1.0}, jnp.ones(3))  # same shapes: no second trace
wide = f({"a": jnp.arange(4.0)}, jnp.ones(4))  # new shapes: a program of their own
print(len(traced), float(out["value"]), float(out2["value"]), float(wide["value"]))
"""


def _stored(tmp_path, **env_extra):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(GRANULAR_HAMMER_JAX_CACHE="", XDG_CACHE_HOME=str(tmp_path / "xdg"), **env_extra)
    done = subprocess.run([sys.executable, "-c", STORED], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    traced, *values = done.stdout.split()
    return int(traced), [float(v) for v in values]


def test_stored_programs_are_loaded_not_traced(tmp_path):
    import numpy as np

    expected = [np.sum(np.arange(3.0) * np.sin(1.0)), np.sum((np.arange(3.0) + 1) * np.sin(1.0)),
                np.sum(np.arange(4.0) * np.sin(1.0))]
    traced, values = _stored(tmp_path)
    assert traced == 2  # two shapes, each traced once
    np.testing.assert_allclose(values, expected, rtol=1e-14)
    folder = tmp_path / "xdg" / "granular-hammer" / "jax-programs"
    files = sorted(folder.glob("program-*.jaxexport"))
    assert len(files) == 2
    traced, values = _stored(tmp_path)  # a new process loads both
    assert traced == 0
    np.testing.assert_allclose(values, expected, rtol=1e-14)
    files[0].write_bytes(b"not a program")  # a broken file is traced again, and replaced
    traced, values = _stored(tmp_path)
    assert traced == 1
    np.testing.assert_allclose(values, expected, rtol=1e-14)
    assert _stored(tmp_path)[0] == 0
    # switched off: the compilation cache only, every program traced
    assert _stored(tmp_path, GRANULAR_HAMMER_STORED_PROGRAMS="off")[0] == 2


def test_identity_only_where_stable_across_processes():
    import functools

    from granular_hammer.compile_cache import identity
    from granular_hammer.inference.model import Priors, bound_model

    assert identity(bound_model()) == identity(bound_model(Priors()))
    assert identity(bound_model()) != identity(bound_model(noise="measurement"))
    assert identity(lambda x: x) is None  # a lambda has no name to keep
    assert identity(functools.partial(print, object())) is None  # a memory address
