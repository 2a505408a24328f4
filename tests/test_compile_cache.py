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
