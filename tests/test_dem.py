"""DEM smoke test: a bed of a few hundred grains, two blows, through the command line;
the data set it writes passes validation, and a run stopped after one blow resumes
from its restart file where it stopped."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from granular_hammer.cli import main
from granular_hammer.data.schema import load_dataset
from granular_hammer.dem.spec import SpecError, load_campaign

pytest.importorskip("lammps", reason="the DEM extra (pip install 'granular-hammer[dem]')")

SPEC = """
[material]
grain_diameter_min_m = 1.8e-3
grain_diameter_max_m = 2.2e-3
normal_stiffness_n_m = 3000.0
time_step_fraction = 0.0833333333

[run]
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
    # the packing around the impactor after that blow, at the tip the runner recorded
    from granular_hammer.dem.campaign import packing_after_blows

    packing = packing_after_blows(load_campaign(spec), out, "cup",
                                  out / "state" / "beds" / "cup.restart.gz",
                                  [("smoke", 1, out / "state" / "smoke" / "blow_001.restart.gz")])
    assert sorted(packing["region"]) == ["beside", "far", "under", "under_deeper"]
    far = packing.set_index("region").loc["far"]  # 18-23 mm from the axis of a 21 mm cup
    assert np.isnan(far["packing"]) and np.isnan(far["change"])
    assert packing["tip_depth_m"].to_numpy() == pytest.approx(first, abs=1e-9)
    under = packing.set_index("region").loc["under"]  # reaches below this shallow cup's floor
    assert 0.1 < under["packing"] < 0.7 and 0.1 < under["pristine_packing"] < 0.7
    # a copy of the stopped run goes on from its restart file
    assert main(["dem", str(spec), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "smoke: resumed after blow 1" in text and "smoke: 2 blows, finished" in text
    state = json.loads((out / "state" / "smoke" / "state.json").read_text())
    assert state["blows_done"] == 2 and state["depths_m"][0] == first
    assert state["depths_m"][1] > first  # the second blow drives it deeper
    # the depths a lag after each first stop: never below the blow's deepest point
    after = state["depth_after_stop_m"]
    assert len(after) == 2 and all(set(a) == {"2.5 ms", "5 ms", "10 ms", "20 ms", "40 ms"}
                                   for a in after)
    for record, deepest in zip(after, state["deepest_m"], strict=True):
        assert record["2.5 ms"] is not None
        assert all(z <= deepest + 1e-9 for z in record.values() if z is not None)
    # the first stop and the least depth after it: neither below the deepest point,
    # the least depth no deeper than the stop, nor than any lag's depth
    for k, (stop, shallowest) in enumerate(zip(state["first_stop_depth_m"],
                                               state["shallowest_after_stop_m"], strict=True)):
        assert shallowest <= stop + 1e-12 and stop <= state["deepest_m"][k] + 1e-9
        assert all(shallowest <= z + 1e-12 for z in after[k].values() if z is not None)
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
    # the same folder under a changed spec is refused, naming what changed
    changed = tmp_path / "stiffer.toml"
    changed.write_text(spec.read_text().replace("normal_stiffness_n_m = 3000.0",
                                                "normal_stiffness_n_m = 12000.0"))
    capsys.readouterr()
    assert main(["dem", str(changed), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "state.json" in err and "normal_stiffness_n_m 3000.0 -> 12000.0" in err
    assert (out / "impacts.csv").read_text() == before
    # a bed of the same name but another size is not reused
    from granular_hammer.dem import campaign as runner

    wider = tmp_path / "wider.toml"
    wider.write_text(spec.read_text().replace("width_m = 0.021", "width_m = 0.025"))
    with pytest.raises(runner.SpecChanged, match=r"cup.json.*width_m 0.021 -> 0.025"):
        runner.bed_ready(load_campaign(wider), "cup", out, 1, print)


def test_a_state_ahead_of_its_restart_resumes_from_the_restart(spec, tmp_path, capsys):
    """The campaign script commits restarts less often than states: a checkout with a
    state after blow 2 and only the restart after blow 1 recomputes blow 2 from that
    restart, and gets the same depth (the engine is deterministic on one thread)."""
    longer = tmp_path / "three.toml"
    longer.write_text(spec.read_text().replace("blows = 2", "blows = 3"))
    out = tmp_path / "out"
    folder = out / "state" / "smoke"
    assert main(["dem", str(longer), "--out", str(out), "--max-blows", "1"]) == 0
    kept = tmp_path / "blow_001.restart.gz"
    shutil.copy(folder / "blow_001.restart.gz", kept)
    assert main(["dem", str(longer), "--out", str(out), "--max-blows", "1"]) == 0
    ahead = json.loads((folder / "state.json").read_text())
    assert ahead["blows_done"] == 2 and ahead["restart"] == "blow_002.restart.gz"
    assert sorted(p.name for p in folder.glob("blow_*")) == ["blow_002.compact.npz",
                                                             "blow_002.restart.gz"]
    # what a checkout of a progress commit holds
    (folder / "blow_002.restart.gz").unlink()
    (folder / "blow_002.compact.npz").unlink()
    shutil.copy(kept, folder / "blow_001.restart.gz")
    capsys.readouterr()
    assert main(["dem", str(longer), "--out", str(out), "--max-blows", "1"]) == 0
    text = capsys.readouterr().out
    assert ("state after blow 2 but the newest file to resume from is blow_001.restart.gz"
            in text)
    state = json.loads((folder / "state.json").read_text())
    assert state["blows_done"] == 2 and len(state["wall_clock_s"]) == 2
    assert state["depths_m"] == pytest.approx(ahead["depths_m"], rel=0, abs=1e-9)
    # no restart and no checkpoint at all: refused with the reason, nothing changed
    (folder / "blow_002.restart.gz").unlink()
    (folder / "blow_002.compact.npz").unlink()
    assert main(["dem", str(longer), "--out", str(out)]) == 2
    assert "cannot be resumed" in capsys.readouterr().err
    assert json.loads((folder / "state.json").read_text()) == state


def _spheres(lmp):
    n = lmp.extract_setting("nlocal")
    order = np.argsort(np.array(lmp.numpy.extract_atom("id"))[:n])
    return {k: np.array(lmp.numpy.extract_atom(k))[:n][order]
            for k in ("x", "radius", "rmass", "type")}


def test_a_compact_checkpoint_resumes_a_series_as_its_restart_does(spec, tmp_path, capsys):
    """Issue 37.7. A compact checkpoint (centres, diameters, masses, types, velocities; no
    contact history) holds the same spheres as the restart of the same blow; held
    still for 2000 steps, its grains move a median < 1 um from where the restart's
    grains go (the slip of the contacts whose tangential spring was lost; a rattler
    may move far more, so the median); and a checkout without restarts or bed resumes
    from it, reaching rest depths within 0.25 mm of the restart's.

    Why 0.25 mm and not the issue's 0.05: the engine's rest depth is chaotic. Resumed
    from the same restart with every grain displaced by 1e-12 m, this bed's next three
    rest depths moved by 0.004-0.14 mm (seeds 7 and 8, 2026-12-22); the checkpoint
    moved them by 0.03-0.11 mm. No checkpoint short of a bit-exact one can do better
    than that floor, and the convergence study compares stiffnesses against it."""
    from granular_hammer.dem import engine, store

    longer = tmp_path / "three.toml"
    longer.write_text(spec.read_text().replace("blows = 2", "blows = 3"))
    full, compact = tmp_path / "full", tmp_path / "compact"
    assert main(["dem", str(longer), "--out", str(full), "--max-blows", "1"]) == 0
    folder = full / "state" / "smoke"
    state = json.loads((folder / "state.json").read_text())
    spheres = state["bed_info"]["grains"] - state["grains_removed"] + state["impactor_spheres"]
    assert (folder / "blow_001.compact.npz").stat().st_size < 70 * spheres
    campaign = load_campaign(longer)
    series = campaign.series[0]
    by_restart = engine.resume_series(campaign, series,
                                      store.gunzip_file(folder / "blow_001.restart.gz", tmp_path),
                                      engine.SeriesState(state))
    by_checkpoint = engine.open_compact(campaign, series, folder / "blow_001.compact.npz",
                                        engine.SeriesState(state))
    try:
        a, b = _spheres(by_restart), _spheres(by_checkpoint)
        for key in ("x", "radius", "type"):
            np.testing.assert_array_equal(a[key], b[key])
        np.testing.assert_array_equal(a["rmass"], b["rmass"])
        by_restart.command("run 2000")
        by_checkpoint.command("run 2000")
        a, b = _spheres(by_restart), _spheres(by_checkpoint)
        grains = a["type"] == engine.GRAIN
        shift = np.linalg.norm(a["x"][grains] - b["x"][grains], axis=1)
        assert 0 < np.median(shift) < 1e-6
    finally:
        by_restart.close()
        by_checkpoint.close()
    shutil.copytree(full, compact)
    (compact / "state" / "smoke" / "blow_001.restart.gz").unlink()
    shutil.rmtree(compact / "state" / "beds")  # a checkout: the bed's restart is not in git
    assert main(["dem", str(longer), "--out", str(full)]) == 0
    capsys.readouterr()
    assert main(["dem", str(longer), "--out", str(compact)]) == 0
    text = capsys.readouterr().out
    assert "resumed after blow 1 from the compact checkpoint blow_001.compact.npz" in text
    assert "pouring" not in text
    depths = [json.loads((out / "state" / "smoke" / "state.json").read_text())["depths_m"]
              for out in (full, compact)]
    assert depths[1][0] == depths[0][0]
    np.testing.assert_allclose(depths[1][1:], depths[0][1:], rtol=0, atol=2.5e-4)
    assert not list((compact / "state" / "smoke").glob("blow_*"))  # finished: dropped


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


def test_blow_measurement_settings_are_checked_and_recorded_only_when_changed(tmp_path):
    """``[run] trace``, ``first_stop_after_s`` and ``stop_check_s``: refused when out of
    range (naming the key), absent from a state's settings at their defaults (so the
    states written before they existed resume), recorded when changed (so a series
    never mixes two force records)."""
    from granular_hammer.dem.store import run_settings

    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    plain = run_settings(load_campaign(spec))
    assert not {"trace", "first_stop_after_s", "stop_check_s"} & set(plain)
    spec.write_text(SPEC.replace("[run]\n", '[run]\ntrace = "averaged"\nstop_check_s = 5e-5\n'))
    changed = run_settings(load_campaign(spec))
    assert changed["trace"] == "averaged" and changed["stop_check_s"] == 5e-5
    assert "first_stop_after_s" not in changed
    for line, key in (('trace = "smoothed"', "trace"), ("stop_check_s = 0.0", "stop_check_s"),
                      ("first_stop_after_s = -1e-3", "first_stop_after_s"),
                      ("end_after_stop_s = -0.01", "end_after_stop_s"),
                      ('insertion = "drill"', "insertion"),
                      ("push_speed_m_s = 0", "push_speed_m_s")):
        spec.write_text(SPEC.replace("[run]\n", f"[run]\n{line}\n"))
        with pytest.raises(SpecError, match=rf"\[run\]: {key}"):
            load_campaign(spec)


def test_a_blow_ends_a_lag_after_its_first_stop_where_the_impactor_is_then_still(spec,
                                                                                  tmp_path):
    """``[run] end_after_stop_s`` (issue 37.5): a blow whose impactor is slower than the
    rest speed at that lag after its first stop ends there (its simulated time is the
    penetration plus the lag), else the rest rule ends it; ``ended_after_stop`` says
    which, the rest check measures how far it moved after, and the setting is recorded
    in the state (so a series never mixes two rules)."""
    lag, check = 0.02, 0.05
    early = tmp_path / "early.toml"
    early.write_text(SPEC.replace("[run]\n", f"[run]\nend_after_stop_s = {lag}\n"
                                  f"rest_check_s = {check}\nrest_check_every = 1\n"))
    out = tmp_path / "out"
    assert main(["dem", str(early), "--out", str(out)]) == 0
    state = json.loads((out / "state" / "smoke" / "state.json").read_text())
    assert state["settings"]["end_after_stop_s"] == lag
    ended = state["ended_after_stop"]
    assert len(ended) == 2 and all(isinstance(e, bool) for e in ended)
    dt = json.loads((out / "provenance.json").read_text())["contact"]["time_step"]
    for e, total, stop in zip(ended, state["blow_seconds"], state["penetration_seconds"],
                              strict=True):
        if e:
            assert total - check == pytest.approx(stop + lag, abs=3 * dt)
        else:
            assert total - check > stop + lag
    assert all(shift is not None and abs(shift) < 1e-3 for shift in state["rest_shift_m"])
    assert "after the impactor first stops" in json.loads(
        (out / "provenance.json").read_text())["rest"]["relaxation"]
    # without the key the state's settings lack it: states written before it resume
    from granular_hammer.dem.store import run_settings

    assert "end_after_stop_s" not in run_settings(load_campaign(spec))


def test_a_pushed_impactor_goes_in_without_deleting_the_grains_in_its_way(tmp_path):
    """``[run] insertion = "push"`` (issue 37.5): the impactor is driven down from one
    grain above the surface to z0 instead of created there with the grains in its way
    deleted. It removes no grain (deletion removes dozens here), starts within a few
    grains above the surface, takes its travel / v of simulated time, leaves no grain
    inside the impactor, and is recorded in the state."""
    from granular_hammer.dem.lammps import bed_centre, read_bodies
    from granular_hammer.dem.store import gunzip_file, run_settings

    speed = 0.1
    push = tmp_path / "push.toml"
    push.write_text(SPEC.replace("[run]\n", f'[run]\ninsertion = "push"\n'
                                 f"push_speed_m_s = {speed}\n"))
    plain = tmp_path / "plain.toml"
    plain.write_text(SPEC)
    states = {}
    for name, spec in (("plain", plain), ("push", push)):
        out = tmp_path / name
        assert main(["dem", str(spec), "--out", str(out), "--max-blows", "1"]) == 0
        states[name] = json.loads((out / "state" / "smoke" / "state.json").read_text())
    pushed, deleted = states["push"], states["plain"]
    assert "insertion" not in deleted and "insertion" not in run_settings(load_campaign(plain))
    assert pushed["insertion"] == "push" and pushed["settings"]["insertion"] == "push"
    assert pushed["settings"]["push_speed_m_s"] == speed
    campaign = load_campaign(push)
    dt = campaign.material.contact()["time_step"]
    travel = pushed["push_start_m"] - pushed["tip0_z_m"]
    assert 0 < travel - campaign.series[0].initial_depth_m < 3 * campaign.material.grain_diameter_m
    assert pushed["push_seconds"] == pytest.approx(travel / speed, abs=dt)
    assert deleted["grains_removed"] > 30 and pushed["grains_removed"] == 0
    assert pushed["depths_m"][0] > campaign.series[0].initial_depth_m  # the blow drove it on
    # no grain's centre inside the impactor's cylinder after the blow
    x, r, kind = read_bodies(gunzip_file(tmp_path / "push" / "state" / "smoke" /
                                         pushed["restart"], tmp_path))
    cx, cy = bed_centre(campaign.beds["cup"])
    tip = pushed["surface_m"] - pushed["depths_m"][0]
    radius = 0.5 * campaign.series[0].impactor_diameter_m
    grain = kind == 1
    inside = ((np.hypot(x[:, 0] - cx, x[:, 1] - cy) < radius - r)
              & (x[:, 2] > tip + radius * 3**0.5) & (x[:, 2] < pushed["surface_m"]))
    assert not np.any(inside & grain)


def test_the_early_end_falls_back_to_the_rest_rule_where_the_impactor_still_moves():
    """No engine needed: the blow's phases on a stand-in whose impactor moves at a
    given speed. Slower than the rest speed at the lag: it ends there; faster: the rest
    rule runs on (here it fails at once, so the test sees it was called)."""
    from dataclasses import replace

    from granular_hammer.dem import blow as blows
    from granular_hammer.dem.spec import load_campaign as load

    class Engine:
        def __init__(self, speed):
            self.speed, self.commands = speed, []

        def command(self, text):
            self.commands.append(text)

        def extract_variable(self, name):
            return {"vz": self.speed, "zc": 0.0}[name]

    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spec.toml"
        path.write_text(SPEC)
        campaign = replace(load(path), end_after_stop_s=0.02, max_blow_time_s=1e-9)
    series, state = campaign.series[0], {"blows_done": 0}
    dt = 1e-5
    slow = blows._Runner(Engine(-0.5 * campaign.rest_speed_m_s), dt, campaign, series, state)
    assert slow.to_rest() is True and slow.steps == int(0.02 / dt)
    moving = blows._Runner(Engine(-2 * campaign.rest_speed_m_s), dt, campaign, series, state)
    with pytest.raises(blows.BlowFailed, match="still moves"):
        moving.to_rest()
    assert moving.steps > int(0.02 / dt)
    off = blows._Runner(Engine(0.0), dt, replace(campaign, end_after_stop_s=0.0), series, state)
    with pytest.raises(blows.BlowFailed):
        off.to_rest()  # the rest rule at once: fails here at max_blow_time_s
    assert off.steps < int(0.02 / dt)


def test_impactor_shell_is_a_cylinder_with_a_60_degree_cone():
    import math

    from granular_hammer.dem.engine import impactor_shell
    from granular_hammer.dem.spec import Material, Series

    material = Material()
    series = Series("s", "b", 0.016, 0.01, 0.02, 0.06, 0.024)
    points, diameter = impactor_shell(series, material, tip_z=0.05, length=0.08)
    a = 0.5 * diameter
    r = np.hypot(points[:, 0], points[:, 1])
    assert points[:, 2].min() - a == pytest.approx(0.05, abs=1e-12)  # the tip
    assert r.max() + a == pytest.approx(0.008, rel=1e-9)  # touches d/2 from inside
    cone = points[:, 2] < 0.05 + 0.8 * 0.016 * math.cos(math.radians(30)) * 0.9
    apex = 0.05 + a - a / math.sin(math.radians(30))
    # cone spheres lie inside the 30-degree half-angle cone from the apex
    half_angle = np.degrees(np.arctan2(r[cone] + a / math.cos(math.radians(30)),
                                       points[cone, 2] - apex))
    assert np.all(half_angle <= 30.0 + 1e-6)
    assert points[:, 2].max() < 0.05 + 0.08 + 1e-12
    # neighbouring shell spheres are closer than a grain, so no grain gets inside
    top = points[np.isclose(points[:, 2], points[-1, 2])]
    gap = np.hypot(*(top[1, :2] - top[0, :2])) - diameter
    assert gap < material.grain_diameter_min_m


def test_uehara_depth_by_hand():
    from granular_hammer.dem.campaign import uehara_depth

    # d = (0.14/mu) (rho_b/rho_g)^(1/2) D^(2/3) H^(1/3)
    by_hand = 0.14 / 0.4 * (7800 / 2500) ** 0.5 * 0.016 ** (2 / 3) * 0.12 ** (1 / 3)
    assert uehara_depth(0.4, 7800, 2500, 0.016, 0.12) == pytest.approx(by_hand, rel=1e-12)


class _Stop(Exception):
    pass


def _stopped_at_first_save(campaign, beds):
    """Pour the spec's bed into ``beds``, saving after every chunk, and stop it at its
    first save (as a session that ends would)."""
    from granular_hammer.dem import bed_store

    def stop_at_first_save(line):
        if "pour saved" in line:
            raise _Stop(line)

    with pytest.raises(_Stop):
        bed_store.prepare(campaign, "cup", beds / "cup.json", beds / "cup.restart.gz", 1,
                          stop_at_first_save, checkpoint_every_s=0.0)


def test_a_pour_resumes_from_its_compact_save_where_its_restart_is_gone(spec, tmp_path):
    """Each save of a pour also writes the spheres alone (``.compact.npz``, what git
    keeps): a checkout without the restart file goes on from it, in the phase it was
    saved in, to a bed of the same grains."""
    from granular_hammer.dem import bed_store
    from granular_hammer.dem import checkpoint as compacts

    campaign = load_campaign(spec)
    beds = tmp_path / "checkout" / "beds"
    restart, info_path = beds / "cup.restart.gz", beds / "cup.json"
    _stopped_at_first_save(campaign, beds)
    saved = beds / "cup.pour_001.restart.gz"
    compact = beds / f"cup.pour_001{compacts.SUFFIX}"
    assert saved.exists() and compact.exists()
    assert bed_store.saved_pours(beds, "cup")[0][1] == saved  # the restart where both are
    saved.unlink()  # what a fresh checkout holds
    assert bed_store.saved_pours(beds, "cup")[0][1] == compact
    arrays = compacts.load(compact)
    lines = []
    resumed = bed_store.prepare(campaign, "cup", info_path, restart, 1, lines.append,
                                checkpoint_every_s=1e9)
    assert any("pour resumed from save 1 (pour" in line for line in lines)
    assert resumed["grains"] == len(arrays["id"]) and resumed["resumed_pour"] is True
    assert 0.5 < resumed["packing_fraction"] < 0.66
    assert sorted(p.name for p in beds.iterdir()) == ["cup.json", "cup.restart.gz"]


def test_a_stopped_pour_resumes_from_its_last_save(spec, tmp_path):
    """A pour is saved while it runs (here after every chunk); stopped after its first
    save, it goes on from that save, ends with a bed like an unbroken pour's, and
    leaves no save behind."""
    from granular_hammer.dem import bed_store, store

    campaign = load_campaign(spec)
    settings = store.material_settings(campaign)

    beds = tmp_path / "stopped" / "beds"
    restart, info_path = beds / "cup.restart.gz", beds / "cup.json"
    _stopped_at_first_save(campaign, beds)
    assert not restart.exists() and not info_path.exists()
    saves = bed_store.saved_pours(beds, "cup")
    assert [n for n, _, _ in saves] == [1]
    saved = json.loads(saves[0][2].read_text())
    assert saved["phase"] == "pour" and saved["poured_s"] > 0 and saved["settings"] == settings
    lines = []
    resumed = bed_store.prepare(campaign, "cup", info_path, restart, 1, lines.append,
                              checkpoint_every_s=1e9)
    assert any("pour resumed from save 1 (pour" in line for line in lines)
    assert restart.exists() and json.loads(info_path.read_text())["grains"] == resumed["grains"]
    assert sorted(p.name for p in beds.iterdir()) == ["cup.json", "cup.restart.gz"]
    assert resumed["resumed_pour"] is True
    whole = bed_store.prepare(campaign, "cup", tmp_path / "whole" / "cup.json",
                            tmp_path / "whole" / "cup.restart.gz", 1, lambda line: None)
    assert resumed["grains"] == whole["grains"] and resumed["box_top_m"] == whole["box_top_m"]
    assert resumed["simulated_s"] > saved["poured_s"]
    # chaos: not the same grains' places, the same bed to within a grain's layering
    assert resumed["packing_fraction"] == pytest.approx(whole["packing_fraction"], abs=0.02)
    assert resumed["surface_m"] == pytest.approx(whole["surface_m"], abs=2.2e-3)
    # a save from the settling under the working friction resumes in that phase (here
    # the pour's save relabelled, which runs the same commands as a real one)
    _stopped_at_first_save(campaign, tmp_path / "late")
    saved_path = bed_store.saved_pours(tmp_path / "late", "cup")[0][2]
    saved_path.write_text(json.dumps({**json.loads(saved_path.read_text()), "phase": "settle"}))
    lines = []
    late = bed_store.prepare(campaign, "cup", tmp_path / "late" / "cup.json",
                           tmp_path / "late" / "cup.restart.gz", 1, lines.append)
    assert any("pour resumed from save 1 (settle" in line for line in lines)
    assert late["grains"] == whole["grains"] and 0.5 < late["packing_fraction"] < 0.66
    # a save made under other grains or contacts is refused, naming the file
    _stopped_at_first_save(campaign, tmp_path / "other")
    saved_path = bed_store.saved_pours(tmp_path / "other", "cup")[0][2]
    changed = json.loads(saved_path.read_text())
    changed["settings"]["friction"] = 0.9
    saved_path.write_text(json.dumps(changed))
    with pytest.raises(store.SpecChanged, match="cup.pour_001.json"):
        bed_store.prepare(campaign, "cup", tmp_path / "other" / "cup.json",
                        tmp_path / "other" / "cup.restart.gz", 1, lambda line: None)
    # and so is a save of a bed of another size under the same name
    changed["settings"]["friction"] = settings["friction"]
    changed["bed"]["width_m"] = 0.03
    saved_path.write_text(json.dumps(changed))
    with pytest.raises(store.SpecChanged, match="width_m 0.03 -> 0.021"):
        bed_store.prepare(campaign, "cup", tmp_path / "other" / "cup.json",
                        tmp_path / "other" / "cup.restart.gz", 1, lambda line: None)


def test_packing_near_impactor_on_a_cubic_lattice():
    """Spheres of diameter a on a simple cubic lattice of spacing a fill pi/6 of space:
    every region gives that to 3 %, across the periodic box's edges too (the axis is
    the box's centre; the lattice is shifted so that the regions straddle the edges)."""
    from granular_hammer.dem.engine import GRAIN, IMPACTOR, packing_near_impactor
    from granular_hammer.dem.spec import Bed

    a, d, width = 1e-3, 16e-3, 64e-3
    axis = np.arange(0.5 * a, width, a)
    depth_axis = np.arange(0.5 * a, 0.1, a)
    x, y, z = np.meshgrid(axis, axis, depth_axis, indexing="ij")
    points = np.c_[x.ravel(), y.ravel(), z.ravel()]
    points[:, :2] = (points[:, :2] + 0.3 * width) % width  # the lattice wraps round
    radius = np.full(len(points), 0.5 * a)
    kind = np.full(len(points), GRAIN)
    kind[:10] = IMPACTOR  # the impactor's spheres are not grains
    bed = Bed("box", "periodic", width, 0.1)
    regions = packing_near_impactor(points, radius, kind, bed, 0.1, 0.04, d)
    for name, value in regions.items():
        assert value == pytest.approx(np.pi / 6, rel=0.03), name


def test_every_committed_spec_loads_and_every_study_state_resumes_under_its_spec():
    """Each spec under ``data/dem`` loads, and each stiffness-study folder's committed
    series states were computed with its spec's settings: a next session resumes every
    series instead of meeting SpecChanged (a state's settings amended by hand, as the
    Hertz series' end of blow was at blow 0, must match the spec it runs under)."""
    from granular_hammer.dem.store import check_settings, run_settings

    root = Path(__file__).parent.parent / "data" / "dem"
    specs = sorted(root.rglob("*.toml"))
    assert len(specs) > 10
    resumable = 0
    for spec in specs:
        campaign = load_campaign(spec)
        for state_path in sorted((spec.with_suffix("") / "state").glob("*/state.json")):
            state = json.loads(state_path.read_text())
            check_settings(state.get("settings"), run_settings(campaign), state_path)
            resumable += 1
    assert resumable >= 10


def test_every_pour_a_study_spec_settles_again_has_a_spec_that_pours_the_same_bed():
    """``lanes.sh`` makes a missing pour ``beds/<pour>.restart.gz`` (a fresh machine) from
    ``<pour>.toml`` beside the specs, keeping ``state/beds/<bed>.restart.gz`` of that
    spec's bed: so each such pour needs that spec, pouring (not settling again) a bed of
    the same shape, size and seed as the bed that settles it again."""
    import dataclasses

    here = Path(__file__).parent.parent / "data" / "dem" / "stiffness"
    found = 0
    for spec in sorted(here.glob("*.toml")):
        for bed in load_campaign(spec).beds.values():
            if not bed.resettle_from.startswith("beds/"):
                continue
            pour = here / (Path(bed.resettle_from).name.removesuffix(".restart.gz") + ".toml")
            assert pour.exists(), f"{spec.name}: no {pour.name} to make {bed.resettle_from}"
            poured = list(load_campaign(pour).beds.values())
            assert len(poured) == 1 and not poured[0].resettle_from, pour.name
            same = {"name": "", "resettle_from": ""}
            assert (dataclasses.replace(poured[0], **same)
                    == dataclasses.replace(bed, **same)), (spec.name, pour.name)
            found += 1
    assert found >= 10
