"""The command line as a separate process: it exits promptly after its work, shows
each warning once, and sets up one CPU device per chain for every sampling command."""

import os
import shutil
import subprocess
import sys
import textwrap

import pandas as pd

from granular_hammer.data.shipped import shipped_data_dir


def _run(script: str, timeout: float = 120.0, **env):
    environment = {**os.environ, "GRANULAR_HAMMER_JAX_CACHE": "off", **env}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True,
                          text=True, timeout=timeout, env=environment)


def test_a_warning_during_a_command_is_shown_once_and_the_process_exits():
    """The recorded warnings used to be replayed inside the recorder: each replay was
    recorded again, an endless loop after the command's last line."""
    script = f"""
        import sys, warnings
        from granular_hammer import cli
        from granular_hammer.data.schema import DataWarning

        original = cli.data_commands.validate

        def noisy(args):
            warnings.warn("a library complains", UserWarning)
            warnings.warn("a suspicious series", DataWarning)
            return original(args)

        parser = cli.build_parser
        def patched():
            p = parser()
            p._subparsers._group_actions[0].choices["validate"].set_defaults(func=noisy)
            return p
        cli.build_parser = patched
        sys.exit(cli.main(["validate", {str(shipped_data_dir())!r}]))
    """
    done = _run(script, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr.count("a library complains") == 1, done.stderr
    assert done.stderr.count("UserWarning") == 1, done.stderr
    assert done.stderr.count("warning: a suspicious series") == 1, done.stderr
    assert "experiments" in done.stdout


def test_compare_runs_parallel_chains_on_one_device_per_chain():
    """Every sampling command sets the host device count, compare included (it used
    to fall back silently to vectorised chains)."""
    script = f"""
        import sys
        import pandas as pd
        from granular_hammer import cli, inference
        from granular_hammer.inference import compare

        seen = {{}}

        def stub(dataset, settings, models, fraction, lfo):
            seen["method"] = inference.effective_chain_method(settings)
            return pd.DataFrame({{"x": [0.0]}}), pd.DataFrame({{"model": list(models)}}), {{}}

        compare.compare_models = stub
        import granular_hammer.viz.comparison as comparison
        comparison.comparison_markdown = lambda per, totals, fraction: "stub"
        code = cli.main(["compare", {str(shipped_data_dir())!r}, "--out", sys.argv[1],
                         "--chains", "3"])
        print("method used:", seen["method"])
        sys.exit(code)
    """
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        done = subprocess.run([sys.executable, "-c", textwrap.dedent(script), out],
                              capture_output=True, text=True, timeout=120,
                              env={**os.environ, "GRANULAR_HAMMER_JAX_CACHE": "off"})
    assert done.returncode == 0, done.stderr
    assert "method used: parallel" in done.stdout, done.stdout
    assert "parallel on 3 cpu device(s)" in done.stdout, done.stdout


def test_validate_does_not_import_jax():
    """Checking a data set only reads CSV files: no JAX, diffrax or numpyro."""
    script = f"""
        import sys
        from granular_hammer import cli
        code = cli.main(["validate", {str(shipped_data_dir())!r}])
        heavy = sorted(m for m in ("jax", "diffrax", "numpyro", "equinox") if m in sys.modules)
        print("heavy:", heavy)
        sys.exit(code)
    """
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "heavy: []" in done.stdout, done.stdout


def test_float64_is_switched_on_by_the_call_not_by_importing():
    """Issue 39.3: importing the physics and the inference leaves JAX in float32; the
    physics then refuses to run (Float64Required, naming the call to make), and after
    granular_hammer.enable_float64() it computes in float64 (the closed form against
    the diffrax integrator to 1e-9 m, which float32 could not reach)."""
    script = """
        import jax
        import numpy as np
        import granular_hammer as gh
        import granular_hammer.inference.fit  # noqa: F401
        assert not jax.config.jax_enable_x64, "an import switched float64 on"
        experiment = gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0)
        prefactors = gh.Prefactors(6.0, 15.0)
        try:
            gh.closed_form_series(experiment, prefactors, 5)
        except gh.Float64Required as err:
            print("refused:", err)
        gh.enable_float64()
        exact = gh.closed_form_series(gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0),
                                      gh.Prefactors(6.0, 15.0), 5).depth
        solved = gh.impact_series(gh.Experiment(0.033, 0.21, 0.209, 0.255, 1550.0),
                                  gh.Prefactors(6.0, 15.0), 5).depth
        assert exact.dtype == np.float64, exact.dtype
        np.testing.assert_allclose(solved, exact, rtol=0, atol=1e-9)
        print("float64 ok")
    """
    done = _run(script)
    assert done.returncode == 0, done.stderr
    assert "refused: the impact chain computes in float64" in done.stdout
    assert "granular_hammer.enable_float64()" in done.stdout
    assert "float64 ok" in done.stdout


def test_one_clear_caches_empties_every_registered_cache():
    """Issue 39.3: every cache of compiled programs is registered with
    granular_hammer.caches, and one clear_caches empties them all: a second fit of the
    same shape after it compiles again (its potential is a new object)."""
    script = """
        import granular_hammer as gh
        from granular_hammer import caches
        from granular_hammer.data.replica import make_replica
        from granular_hammer.inference import likelihood, model, posterior, sampling  # noqa
        from granular_hammer.inference.fit import InferenceSettings
        from granular_hammer.inference.potential import potential
        from granular_hammer.inference.problem import prepare
        from granular_hammer.inference.settings import model_of
        from granular_hammer.physics import ode  # noqa: F401

        gh.enable_float64()
        print("registered", caches.registered())
        dataset, _ = make_replica(seed=0, noise=False)
        problem = prepare(dataset, "auto", "lateral")
        settings = InferenceSettings(hierarchical=False)
        bound = model_of(settings, model.Priors(), problem)
        first = potential(bound, problem)
        assert potential(bound, problem) is first
        assert model_of(settings, model.Priors(), problem) is bound
        gh.clear_caches()
        assert model_of(settings, model.Priors(), problem) is not bound
        assert potential(bound, problem) is not first
        print("cleared")
    """
    done = _run(script, timeout=300)
    assert done.returncode == 0, done.stderr
    registered = int(done.stdout.split("registered ")[1].split()[0])
    assert registered >= 8  # solvers, likelihoods, models, potentials, samplers, predictive
    assert "cleared" in done.stdout


def test_progress_goes_through_logging_and_quiet_hides_it(tmp_path):
    """Issue 39.3: the sampler's progress is logged (logger granular_hammer) and the
    command line shows it on stderr; --quiet hides it, the results stay on stdout."""
    data = tmp_path / "data"
    shutil.copytree(shipped_data_dir(), data)
    experiments = pd.read_csv(data / "experiments.csv").head(2)
    experiments.to_csv(data / "experiments.csv", index=False)
    impacts = pd.read_csv(data / "impacts.csv")
    impacts[impacts["experiment_id"].isin(experiments["experiment_id"])].to_csv(
        data / "impacts.csv", index=False)
    (data / "truth.json").unlink(missing_ok=True)
    (data / "truth_per_experiment.csv").unlink(missing_ok=True)
    common = ["infer", str(data), "--chains", "1", "--warmup", "30", "--draws", "30",
              "--no-hierarchical", "--chain-method", "sequential"]
    loud = subprocess.run([sys.executable, "-m", "granular_hammer.cli", *common,
                           "--out", str(tmp_path / "loud")], capture_output=True, text=True,
                          timeout=600)
    quiet = subprocess.run([sys.executable, "-m", "granular_hammer.cli", *common, "--quiet",
                            "--out", str(tmp_path / "quiet")], capture_output=True,
                           text=True, timeout=600)
    assert loud.returncode == 0 and quiet.returncode == 0, loud.stderr + quiet.stderr
    assert "NUTS 1 chain(s)" in loud.stderr
    assert "NUTS" not in quiet.stderr
    assert "verdict:" in loud.stdout and "verdict:" in quiet.stdout
