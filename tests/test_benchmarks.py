"""The benchmark scripts run (smoke runs, marked slow: `pytest -m slow`)."""

import runpy
import sys
from pathlib import Path

import pandas as pd
import pytest

BENCHMARKS = Path(__file__).parent.parent / "benchmarks"


@pytest.mark.slow
def test_sbc_quick_run_writes_ranks_and_coverage(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["sbc.py", "--quick", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_path(str(BENCHMARKS / "sbc.py"), run_name="__main__")
    assert exit_info.value.code == 0
    coverage = pd.read_csv(tmp_path / "sbc_coverage.csv")
    assert set(coverage["model"]) == {"process", "measurement"}
    assert (tmp_path / "sbc_ranks.png").is_file()
    ranks = pd.read_csv(tmp_path / "sbc_replications.csv")
    assert ranks["rank"].between(0, ranks["n_draws"]).all()


@pytest.mark.slow
def test_sbc_quick_run_of_the_hardening_law_checks_beta(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["sbc.py", "--quick", "--law", "lateral+hardening",
                                      "--noise", "process", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_path(str(BENCHMARKS / "sbc.py"), run_name="__main__")
    assert exit_info.value.code == 0
    coverage = pd.read_csv(tmp_path / "sbc_coverage.csv")
    assert set(coverage["model"]) == {"process"}
    assert "beta" in set(coverage["parameter"])


@pytest.mark.slow
def test_sbc_quick_run_of_the_default_path_counts_the_paths(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["sbc.py", "--quick", "--default-path", "--noise",
                                      "process", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_path(str(BENCHMARKS / "sbc.py"), run_name="__main__")
    assert exit_info.value.code == 0
    rows = pd.read_csv(tmp_path / "sbc_replications.csv")
    assert set(rows["path"]) <= {"importance", "nuts"}
    coverage = pd.read_csv(tmp_path / "sbc_coverage.csv")
    assert (coverage["importance_fits"] == (rows.groupby("parameter")["path"].apply(
        lambda p: (p == "importance").sum())).reindex(coverage["parameter"]).to_numpy()).all()


@pytest.mark.slow
def test_inference_benchmark_small_run(tmp_path, monkeypatch):
    out = tmp_path / "inference.csv"
    monkeypatch.setattr(sys, "argv", ["inference.py", "--experiments", "3", "--impacts", "20",
                                      "--chains", "1", "--warmup", "50", "--draws", "50",
                                      "--out", str(out)])
    runpy.run_path(str(BENCHMARKS / "inference.py"), run_name="__main__")
    table = pd.read_csv(out)
    assert list(table["method"]) == ["numpyro NUTS posterior", "scipy least_squares"]


@pytest.mark.slow
def test_laws_benchmark_small_run(tmp_path, monkeypatch):
    out = tmp_path / "laws.csv"
    monkeypatch.setattr(sys, "argv", ["laws.py", "--experiments", "2", "--impacts", "12",
                                      "--chains", "1", "--warmup", "30", "--draws", "30",
                                      "--out", str(out)])
    runpy.run_path(str(BENCHMARKS / "laws.py"), run_name="__main__")
    table = pd.read_csv(out)
    assert list(table["law"]) == ["lateral", "lateral", "lateral+tip", "lateral+hardening",
                                  "power", "power"]
    assert list(table["solver"]) == ["closed_form", "diffrax", "closed_form", "closed_form",
                                     "quadrature", "diffrax"]
    assert (table["second_s"] > 0).all()


@pytest.mark.slow
def test_hardening_cost_benchmark_small_run(tmp_path, monkeypatch):
    out = tmp_path / "hardening_cost.csv"
    monkeypatch.setattr(sys, "argv", ["hardening_cost.py", "--impacts", "10", "--repeats", "1",
                                      "--calls", "2", "--out", str(out)])
    runpy.run_path(str(BENCHMARKS / "hardening_cost.py"), run_name="__main__")
    table = pd.read_csv(out)
    assert list(table["factor"]) == ["skipped", "computed"]
    assert table["log_likelihood"].nunique() == 1
