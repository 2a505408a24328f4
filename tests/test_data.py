"""Data layer: every validation rule refuses a malformed data set with a message that
names file, row and column; round trip; the replica generator."""

import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import granular_hammer as gh
from granular_hammer.cli import main
from granular_hammer.data.replica import make_replica
from granular_hammer.data.schema import (
    DataError,
    DataWarning,
    load_dataset,
    summarize_dataset,
    write_dataset,
)
from granular_hammer.data.shipped import shipped_data_dir

EXPERIMENTS = ("experiment_id,impactor_diameter_m,impactor_mass_kg,hammer_mass_kg,"
               "drop_height_m,bulk_density_kg_m3,container_diameter_m,initial_depth_m,"
               "grain_material,note\n") + """a,0.05,0.46,0.209,0.255,1550,,0.05,glass,first
b,0.033,0.21,0.209,0.255,1550,0.1,0.05,glass,narrow
"""
IMPACTS = """experiment_id,impact,depth_m,photo
a,1,0.0545,p1
a,2,0.0584,p2
a,4,0.0650,p4
b,1,0.0591,p5
b,2,0.0664,p6
"""


def _write(folder, experiments=EXPERIMENTS, impacts=IMPACTS):
    folder.mkdir(parents=True, exist_ok=True)
    if experiments is not None:
        (folder / "experiments.csv").write_text(experiments)
    if impacts is not None:
        (folder / "impacts.csv").write_text(impacts)
    return folder


def _replace_line(text, line, old, new):
    lines = text.splitlines()
    assert old in lines[line - 1]
    lines[line - 1] = lines[line - 1].replace(old, new, 1)
    return "\n".join(lines) + "\n"


def test_good_data_set_loads_with_gaps_and_extra_columns(tmp_path):
    dataset = load_dataset(_write(tmp_path / "ok"))
    depth, mask = dataset.padded()
    assert depth.shape == (2, 4) and dataset.experiment_ids == ["a", "b"]
    np.testing.assert_array_equal(mask, [[1, 1, 0, 1], [1, 1, 0, 0]])
    assert depth[0, 3] == 0.065
    assert np.isinf(dataset.experiment_fields()["container_diameter"][0])
    assert "note" in dataset.experiments and "photo" in dataset.impacts


def test_round_trip_is_identical(tmp_path):
    first = load_dataset(_write(tmp_path / "ok"))
    second = load_dataset(write_dataset(first, tmp_path / "copy"))
    pd.testing.assert_frame_equal(first.experiments, second.experiments)
    pd.testing.assert_frame_equal(first.impacts, second.impacts)
    third = load_dataset(write_dataset(second, tmp_path / "copy2"))
    assert (tmp_path / "copy" / "impacts.csv").read_text() == (
        tmp_path / "copy2" / "impacts.csv").read_text()
    pd.testing.assert_frame_equal(second.experiments, third.experiments)


# (name, experiments text, impacts text, file, row, column, words in the message)
BAD = [
    ("missing file", EXPERIMENTS, None, "impacts.csv", None, None, "file not found"),
    ("missing column", EXPERIMENTS.replace(",hammer_mass_kg", ""), IMPACTS, "experiments.csv",
     1, "hammer_mass_kg", "missing"),
    ("unknown id", EXPERIMENTS, IMPACTS.replace("b,2,", "c,2,"), "impacts.csv", 6,
     "experiment_id", "unknown experiment id 'c'"),
    ("duplicate measurement", EXPERIMENTS, IMPACTS.replace("a,4,", "a,2,"), "impacts.csv", 4,
     "impact", "duplicate"),
    ("duplicate experiment", EXPERIMENTS.replace("\nb,", "\na,"), IMPACTS, "experiments.csv", 3,
     "experiment_id", "duplicate experiment id"),
    ("non-integer impact", EXPERIMENTS, IMPACTS.replace("a,4,", "a,3.5,"), "impacts.csv", 4,
     "impact", "integer"),
    ("zero impact", EXPERIMENTS, IMPACTS.replace("a,4,", "a,0,"), "impacts.csv", 4, "impact",
     "integer >= 1"),
    ("text in numeric", EXPERIMENTS.replace("0.46", "heavy"), IMPACTS, "experiments.csv", 2,
     "impactor_mass_kg", "not a finite number"),
    ("nan depth", EXPERIMENTS, IMPACTS.replace("0.0584", "nan"), "impacts.csv", 3, "depth_m",
     "not a finite number"),
    ("empty value", EXPERIMENTS.replace("0.209,0.255,1550,0.1", "0.209,,1550,0.1"), IMPACTS,
     "experiments.csv", 3, "drop_height_m", "empty"),
    ("non-positive mass", EXPERIMENTS.replace("0.46", "-0.46"), IMPACTS, "experiments.csv", 2,
     "impactor_mass_kg", "> 0"),
    ("zero diameter", EXPERIMENTS.replace("b,0.033", "b,0"), IMPACTS, "experiments.csv", 3,
     "impactor_diameter_m", "> 0"),
    ("zero height", EXPERIMENTS.replace("0.209,0.255,1550,,", "0.209,0,1550,,"), IMPACTS,
     "experiments.csv", 2, "drop_height_m", "> 0"),
    ("zero density", EXPERIMENTS.replace("1550,0.1", "0,0.1"), IMPACTS, "experiments.csv", 3,
     "bulk_density_kg_m3", "> 0"),
    ("density in g/cm3", EXPERIMENTS.replace("1550,0.1", "1.55,0.1"), IMPACTS,
     "experiments.csv", 3, "bulk_density_kg_m3", "g/cm3"),
    ("depth above initial", EXPERIMENTS, IMPACTS.replace("0.0591", "0.0491"), "impacts.csv", 5,
     "depth_m", "above the initial depth"),
    ("diameter in mm", EXPERIMENTS.replace("a,0.05,", "a,50,"), IMPACTS, "experiments.csv", 2,
     "impactor_diameter_m", "millimetres"),
    ("mass in grams", EXPERIMENTS.replace("0.46", "460"), IMPACTS, "experiments.csv", 2,
     "impactor_mass_kg", "grams"),
    ("depth in mm", EXPERIMENTS, IMPACTS.replace("0.0650", "65.0"), "impacts.csv", 4, "depth_m",
     "millimetres"),
    ("container narrower than impactor", EXPERIMENTS.replace(",0.1,", ",0.02,"), IMPACTS,
     "experiments.csv", 3, "container_diameter_m", "not wider than the impactor"),
    ("negative initial depth", EXPERIMENTS.replace("0.1,0.05", "0.1,-0.05"), IMPACTS,
     "experiments.csv", 3, "initial_depth_m", ">= 0"),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_input_is_refused_naming_file_row_column(tmp_path, case):
    _, experiments, impacts, file, row, column, words = case
    folder = _write(tmp_path / "bad", experiments, impacts)
    with pytest.raises(DataError) as info:
        load_dataset(folder)
    err = info.value
    message = str(err)
    assert err.file.endswith(file) and file in message
    assert err.row == row and err.column == column
    if row is not None:
        assert f"row {row}" in message
    if column is not None:
        assert f"column {column}" in message
    assert words in message
    assert "\n" not in message  # one readable line


@pytest.mark.parametrize("case", BAD[:6], ids=[c[0] for c in BAD[:6]])
def test_cli_refuses_bad_data_in_one_line_and_writes_nothing(tmp_path, capsys, case):
    _, experiments, impacts, file, row, column, words = case
    folder = _write(tmp_path / "bad", experiments, impacts)
    out = tmp_path / "out"
    before = sorted(p.name for p in folder.iterdir())
    code = main(["validate", str(folder)])
    err = capsys.readouterr().err
    assert code == 2
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and file in lines[0] and words in lines[0]
    assert "Traceback" not in err
    assert sorted(p.name for p in folder.iterdir()) == before
    assert not out.exists()


def test_simulate_refuses_bad_experiment_table_and_writes_nothing(tmp_path, capsys):
    folder = _write(tmp_path / "bad", EXPERIMENTS.replace("0.46", "-0.46"), None)
    out = tmp_path / "out"
    code = main(["simulate", str(folder / "experiments.csv"), "--kv", "6", "--kz", "15",
                 "--out", str(out)])
    assert code == 2 and "impactor_mass_kg" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("beta, message", [("nan", "--hardening must be"),
                                           ("-500", "--hardening must be"),
                                           ("-8", "implausibly large")])
def test_simulate_refuses_a_hardening_it_cannot_simulate_and_writes_nothing(tmp_path, capsys,
                                                                            beta, message):
    folder = _write(tmp_path / "ok", EXPERIMENTS, None)
    out = tmp_path / "out"
    code = main(["simulate", str(folder / "experiments.csv"), "--kv", "6", "--kz", "15",
                 "--law", "lateral+hardening", "--hardening", beta, "--impacts", "40",
                 "--solver", "closed_form", "--out", str(out)])
    assert code == 2 and message in capsys.readouterr().err
    assert not out.exists()


def test_non_monotonic_series_warns_but_loads(tmp_path):
    folder = _write(tmp_path / "wobbly", impacts=IMPACTS.replace("a,2,0.0584", "a,2,0.0525"))
    with pytest.warns(DataWarning, match="row 3, column depth_m.*rises by 2.0 mm"):
        load_dataset(folder)
    # within noise: no warning
    folder = _write(tmp_path / "noisy", impacts=IMPACTS.replace("a,2,0.0584", "a,2,0.0540"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_dataset(folder)


def test_validate_prints_summary(tmp_path, capsys):
    assert main(["validate", str(_write(tmp_path / "ok"))]) == 0
    out = capsys.readouterr().out
    assert "experiments: 2" in out and "missing photos (gaps): 1" in out
    assert "d/D >= 0.3: 1" in out


def test_shipped_replica_passes_validation_and_is_labelled_synthetic():
    folder = shipped_data_dir()
    dataset = load_dataset(folder)
    assert len(dataset.experiments) >= 15
    summary = summarize_dataset(dataset)
    assert "OK" in summary
    readme = (folder.parent / "README.md").read_text()
    assert "SYNTHETIC" in readme and "not measurements" in readme
    confinement = dataset.confinement()
    assert confinement.max() >= 0.4 - 1e-9 and (confinement == 0).sum() >= 10


def test_replica_generator_is_deterministic_and_matches_shipped_data():
    first, truth = make_replica(seed=0)
    second, _ = make_replica(seed=0)
    pd.testing.assert_frame_equal(first.impacts, second.impacts)
    other, _ = make_replica(seed=1)
    assert not np.allclose(first.impacts["depth_m"].head(50), other.impacts["depth_m"].head(50))
    shipped = load_dataset(shipped_data_dir())
    pd.testing.assert_frame_equal(first.impacts[["experiment_id", "impact"]],
                                  shipped.impacts[["experiment_id", "impact"]])
    np.testing.assert_allclose(first.impacts["depth_m"], shipped.impacts["depth_m"], rtol=0,
                               atol=1e-12)
    shipped_truth = pd.read_csv(shipped_data_dir() / "truth_per_experiment.csv")
    np.testing.assert_allclose(truth["K_v"], shipped_truth["K_v"], rtol=1e-15)


def test_make_replica_script_regenerates_the_shipped_files(tmp_path):
    """``python data/make_replica.py`` (the command data/README.md gives) runs and
    writes the shipped files again: the same rows, columns and labels, depths to 1e-12 m
    and every other number to 1e-13 of itself (a last digit may differ between
    machines: a fresh clone on 2026-12-25 wrote one per-experiment K_z ...203258 where
    the shipped file has ...203259)."""
    script = Path(__file__).resolve().parents[1] / "data" / "make_replica.py"
    subprocess.run([sys.executable, str(script), "--out", str(tmp_path)], check=True,
                   capture_output=True, text=True)
    shipped = shipped_data_dir()
    for name in ("experiments.csv", "truth_per_experiment.csv"):
        ours, theirs = pd.read_csv(tmp_path / name), pd.read_csv(shipped / name)
        assert list(ours.columns) == list(theirs.columns), name
        numeric = ours.select_dtypes("number").columns
        pd.testing.assert_frame_equal(ours.drop(columns=numeric), theirs.drop(columns=numeric))
        np.testing.assert_allclose(ours[numeric], theirs[numeric], rtol=1e-13, atol=0,
                                   err_msg=name)
    ours, theirs = (json.loads((folder / "truth.json").read_text())
                    for folder in (tmp_path, shipped))
    assert ours.keys() == theirs.keys()
    for key in ours:
        if isinstance(ours[key], (int, float)) and not isinstance(ours[key], bool):
            np.testing.assert_allclose(ours[key], theirs[key], rtol=1e-13, atol=0, err_msg=key)
        else:
            assert ours[key] == theirs[key], key
    ours, theirs = pd.read_csv(tmp_path / "impacts.csv"), pd.read_csv(shipped / "impacts.csv")
    pd.testing.assert_frame_equal(ours[["experiment_id", "impact"]],
                                  theirs[["experiment_id", "impact"]])
    np.testing.assert_allclose(ours["depth_m"], theirs["depth_m"], rtol=0, atol=1e-12)


def test_noise_free_replica_equals_the_model():
    dataset, truth = make_replica(seed=0, noise=False)
    depth, mask = dataset.padded()
    for k, exp_id in enumerate(dataset.experiment_ids):
        row = dataset.experiments.iloc[k]
        lam = truth["lambda_m"].iloc[k]
        experiment = gh.Experiment(row["impactor_diameter_m"], row["impactor_mass_kg"],
                                   row["hammer_mass_kg"], row["drop_height_m"],
                                   row["bulk_density_kg_m3"], initial_depth=row["initial_depth_m"])
        prefactors = gh.Prefactors(6.0, 15.0, lam if np.isfinite(lam) else np.inf)
        n = int(mask[k].sum())
        model = gh.closed_form_series(experiment, prefactors, n, law=bool(np.isfinite(lam)))
        np.testing.assert_allclose(depth[k, :n], model.depth, atol=1e-9, err_msg=exp_id)


def test_simulate_cli_reproduces_closed_form(tmp_path, capsys):
    src = shutil.copy(shipped_data_dir() / "experiments.csv", tmp_path / "experiments.csv")
    for extra, confined in ((["--lambda-m", "0.03"], True), ([], False)):
        out = tmp_path / ("out_c" if confined else "out_u")
        assert main(["simulate", str(src), "--kv", "6", "--kz", "15", "--impacts", "30",
                     "--noise-mm", "0", "--out", str(out), *extra]) == 0
        data = load_dataset(out)
        depth, mask = data.padded()
        assert mask.all() and depth.shape[1] == 30
        lam = 0.03 if confined else np.inf
        exact = gh.physics.closed_form_campaign(data.experiment_batch(),
                                                gh.Prefactors(6.0, 15.0, lam), 30, confined)
        assert np.max(np.abs(depth - np.asarray(exact.depth))) < 1e-9
    assert "simulated 20 experiments x 30 impacts" in capsys.readouterr().out


def test_simulate_cli_noise_is_seeded(tmp_path):
    src = shutil.copy(shipped_data_dir() / "experiments.csv", tmp_path / "experiments.csv")
    runs = []
    for name, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        assert main(["simulate", str(src), "--kv", "6", "--kz", "15", "--impacts", "10",
                     "--noise-mm", "0.3", "--seed", seed, "--out", str(tmp_path / name)]) == 0
        runs.append(load_dataset(tmp_path / name).impacts["depth_m"].to_numpy())
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])
    exact_run = tmp_path / "exact"
    main(["simulate", str(src), "--kv", "6", "--kz", "15", "--impacts", "10", "--out",
          str(exact_run)])
    residual = runs[0] - load_dataset(exact_run).impacts["depth_m"].to_numpy()
    assert 0.2e-3 < residual.std() < 0.4e-3  # the requested 0.3 mm, 200 draws


def test_simulate_cli_reports_impactor_that_cannot_stop(tmp_path, capsys):
    heavy = EXPERIMENTS.replace("0.46", "40.0")  # 392 N of weight against ~30 N of friction
    folder = _write(tmp_path / "heavy", heavy, None)
    out = tmp_path / "out"
    code = main(["simulate", str(folder / "experiments.csv"), "--kv", "6", "--kz", "15",
                 "--weight", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "never comes to rest" in err and "['a']" in err
    assert not out.exists()


def test_the_dem_record_is_of_the_shipped_dem_data_and_its_series_table_rebuilds():
    """data/dem/analysis (the kept record of scripts/dem_analysis.sh) was computed on
    the depths data/dem ships: every series it holds has the data set's depths, blow
    for blow, and its series table is what scripts/dem_digest.py makes of it (the
    README no longer shows it: that campaign is not shown converged, issue 37)."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).parent.parent
    record, data = root / "data" / "dem" / "analysis", root / "data" / "dem"
    residuals = pd.read_csv(record / "residuals.csv")
    impacts = pd.read_csv(data / "impacts.csv")
    merged = residuals.merge(impacts, on=["experiment_id", "impact"], how="left",
                             suffixes=("_record", "_data"))
    assert merged["depth_m_data"].notna().all()
    np.testing.assert_allclose(merged["depth_m_record"], merged["depth_m_data"], rtol=1e-5)
    spec = importlib.util.spec_from_file_location("dem_digest", root / "scripts" / "dem_digest.py")
    digest = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(digest)
    table = digest.series_table(record, pd.read_csv(data / "experiments.csv"))
    assert table == (record / "series_table.md").read_text()
    assert table.count("\n| `dem_") == residuals["experiment_id"].nunique()
