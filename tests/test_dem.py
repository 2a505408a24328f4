"""DEM smoke test: a bed of a few hundred grains, two blows, through the command line;
the data set it writes passes validation, and a run stopped after one blow resumes
from its restart file where it stopped."""

import json
import shutil

import pytest

from granular_hammer.cli import main
from granular_hammer.data import load_dataset
from granular_hammer.dem.spec import SpecError, load_campaign

pytest.importorskip("lammps", reason="the DEM extra (pip install 'granular-hammer[dem]')")

SPEC = """
[material]
grain_diameter_min_m = 1.8e-3
grain_diameter_max_m = 2.2e-3
normal_stiffness_n_m = 3000.0
time_step_fraction = 0.0833333333

[run]
settle_time_s = 0.005
floor_margin_grains = 1.0

[[bed]]
name = "cup"
shape = "cylinder"
width_m = 0.021
height_m = 0.014
seed = 3

[[series]]
id = "smoke"
bed = "cup"
impactor_diameter_m = 0.012
impactor_mass_kg = 0.004
hammer_mass_kg = 0.008
drop_height_m = 0.02
initial_depth_m = 0.006
blows = 2
"""


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    path = tmp_path_factory.mktemp("dem") / "spec.toml"
    path.write_text(SPEC)
    return path


def test_runner_writes_a_valid_data_set_and_resumes_where_it_stopped(spec, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["dem", str(spec), "--out", str(out), "--max-blows", "1"]) == 0
    state = json.loads((out / "state" / "smoke" / "state.json").read_text())
    assert state["blows_done"] == 1 and state["status"] == "running"
    assert state["restart"] == "blow_001.restart.gz"
    assert [p.name for p in (out / "state" / "smoke").glob("*.restart.gz")] == [state["restart"]]
    first = state["depths_m"][0]
    bed = json.loads((out / "state" / "beds" / "cup.json").read_text())
    assert 300 < bed["grains"] < 1000 and 0.5 < bed["packing_fraction"] < 0.66
    # the interrupted run's data set is already valid
    assert len(load_dataset(out).impacts) == 1
    # a copy of the stopped run goes on from its restart file
    assert main(["dem", str(spec), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "smoke: resumed after blow 1" in text and "smoke: 2 blows, finished" in text
    state = json.loads((out / "state" / "smoke" / "state.json").read_text())
    assert state["blows_done"] == 2 and state["depths_m"][0] == first
    assert state["depths_m"][1] > first  # the second blow drives it deeper
    assert not list((out / "state" / "smoke").glob("*.restart.gz"))  # finished: dropped
    dataset = load_dataset(out)
    assert list(dataset.impacts["impact"]) == [1, 2]
    row = dataset.experiments.iloc[0]
    assert row["container_diameter_m"] == pytest.approx(0.021)
    assert row["bulk_density_kg_m3"] == pytest.approx(2500.0 * bed["packing_fraction"])
    assert row["initial_depth_m"] == pytest.approx(0.006)
    provenance = json.loads((out / "provenance.json").read_text())
    assert provenance["engine"].startswith("LAMMPS")
    assert provenance["cost"]["blows"] == 2
    assert main(["validate", str(out)]) == 0
    # a finished campaign run again does nothing and changes nothing
    before = (out / "impacts.csv").read_text()
    assert main(["dem", str(spec), "--out", str(out)]) == 0
    assert (out / "impacts.csv").read_text() == before


def test_bad_specs_are_refused_naming_the_entry(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.replace('bed = "cup"', 'bed = "mug"'))
    with pytest.raises(SpecError, match="series 'smoke': unknown bed 'mug'"):
        load_campaign(bad)
    bad.write_text(SPEC.replace("impactor_diameter_m = 0.012", "impactor_diameter_m = 0.004"))
    assert main(["dem", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "d/d_g" in capsys.readouterr().err
    bad.write_text(SPEC.replace("seed = 3", "seed = 3\ncolour = 1"))
    with pytest.raises(SpecError, match="unknown key"):
        load_campaign(bad)
    shutil.rmtree(tmp_path / "o", ignore_errors=True)
    assert not (tmp_path / "o").exists()
