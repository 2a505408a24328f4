"""Run a campaign of virtual experiments, resumably, and write it as a data set.

Layout of an output folder ``OUT``::

    OUT/experiments.csv, OUT/impacts.csv   the data set (the project's own format)
    OUT/provenance.json                    engine, material, contacts, beds, costs
    OUT/state/beds/<bed>.json              a prepared bed's measurements
    OUT/state/beds/<bed>.restart.gz        the bed (reused by every series in it)
    OUT/state/beds/<bed>.pour_NNN.*        a pour under way, saved every 10 minutes
                                           (restart and progress; removed when done)
    OUT/state/<series>/state.json          depths so far, costs, status
    OUT/state/<series>/blow_NNN.restart.gz the series after its last blow (the one
                                           that state.json names; older ones removed)
    OUT/state/<series>/blow_NNN.compact.npz the same blow as a compact checkpoint
                                           (about 1 MB: what a checkout resumes from)

Every blow rewrites the series' state, its restart file and the data set, each
atomically (a temporary file, then a rename), so a run stopped at any moment
resumes from its last completed blow; a finished series keeps its state and drops
its restart. Bed restarts are kept until every series in the bed has finished.

The folder's files are :mod:`~granular_hammer.dem.store`'s, its beds
:mod:`~granular_hammer.dem.bed_store`'s, its data set and provenance
:mod:`~granular_hammer.dem.records`'; this module runs the series.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.dem import blow as blows
from granular_hammer.dem import checkpoint as compacts
from granular_hammer.dem import engine
from granular_hammer.dem.bed_store import bed_ready, clean_finished_beds
from granular_hammer.dem.records import provenance, write_dataset_from_states
from granular_hammer.dem.spec import Campaign, Series, load_campaign
from granular_hammer.dem.store import (
    STATE,
    CannotResume,
    SpecChanged,
    check_settings,
    gunzip_file,
    run_settings,
    write_json_file,
    write_restart,
)


def rewind_to_resumable(state: dict, folder: Path, say) -> None:
    """Make a running series' state match a file it can resume from.

    The campaign script commits the small state and data often, and a compact
    checkpoint (:mod:`granular_hammer.dem.checkpoint`) at most once a session; the
    full restart files stay out of git. A checkout can then hold a ``state.json``
    that is some blows ahead of the newest file beside it that a series can resume
    from (a restart ``blow_NNN.restart.gz`` or a checkpoint ``blow_NNN.compact.npz``).
    The state is then cut back to that blow (every per-blow list truncated) and
    names it: the later blows are recomputed from it, and nothing is resumed from a
    state it does not match. A restart is preferred to a checkpoint of the same blow."""
    if state.get("restart") and (folder / state["restart"]).exists():
        return
    done = state["blows_done"]
    found = sorted((compacts.blow_of(p), p.name.endswith(".restart.gz"), p.name)
                   for pattern in ("blow_[0-9][0-9][0-9].restart.gz",
                                   f"blow_[0-9][0-9][0-9]{compacts.SUFFIX}")
                   for p in folder.glob(pattern))
    found = [f for f in found if f[0] <= done]
    if not found:
        raise CannotResume(
            f"{folder}: state.json names {state.get('restart')!r} after blow "
            f"{done}, and no restart file or compact checkpoint of an earlier blow is "
            "there: the series cannot be resumed (delete its folder to start it again)")
    keep, _, name = found[-1]
    for key, value in list(state.items()):
        if isinstance(value, list) and len(value) == done:
            state[key] = value[:keep]
    state["blows_done"] = keep
    state["restart"] = name
    if keep < done:
        say(f"{folder.name}: state after blow {done} but the newest file to resume from is "
            f"{name}: resuming from blow {keep} (blows {keep + 1}-{done} are recomputed)")


def run_series(campaign: Campaign, series: Series, out: Path, threads: int = 1,
               max_blows: int | None = None, deadline: float | None = None, say=print) -> dict:
    """Run (or resume) one series up to its number of blows, ``max_blows`` more
    blows, or the ``deadline`` (``time.time()``), whichever comes first."""
    folder = out / STATE / series.id
    state_path = folder / "state.json"
    state = engine.SeriesState(json.loads(state_path.read_text())) if state_path.exists() \
        else None
    if state is not None:
        check_settings(state.get("settings"), run_settings(campaign), state_path)
        if state["status"] != "running":
            return state
        rewind_to_resumable(state, folder, say)
    # a series under way resumes from its own files: its bed is needed only to start it
    bed_info = bed_ready(campaign, series.bed, out, threads, say) if state is None else None

    def checkpoint(lmp, scratch):
        # restart first, then the state that names it, then the older restarts: a
        # stop at any point leaves a state whose restart file exists and matches it
        # (and a compact checkpoint of the same blow, the one a later checkout of a
        # commit resumes from)
        name = f"blow_{state['blows_done']:03d}.restart.gz"
        compact = compacts.name(state["blows_done"])
        write_restart(lmp, folder / name, scratch)
        compacts.save(lmp, folder / compact)
        state["restart"] = name
        write_json_file(state_path, state)
        for old in [*folder.glob("blow_*.restart.gz"), *folder.glob(f"blow_*{compacts.SUFFIX}")]:
            if old.name not in (name, compact):
                old.unlink()

    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        if state is None:
            bed_restart = gunzip_file(out / STATE / "beds" / f"{series.bed}.restart.gz", scratch)
            lmp, state = engine.start_series(campaign, series, bed_restart, bed_info,
                                             threads=threads)
            state["bed_info"] = bed_info
            state["settings"] = run_settings(campaign)
            checkpoint(lmp, scratch)
            say(f"{series.id}: impactor in at z0 = {series.initial_depth_m * 1e3:.1f} mm "
                f"({state['impactor_spheres']} shell spheres, {state['grains_removed']} "
                f"grains removed), v_i = {state['impact_velocity_m_s']:.3f} m/s")
        elif state["restart"].endswith(compacts.SUFFIX):
            lmp = engine.open_compact(campaign, series, folder / state["restart"], state,
                                      threads=threads)
            say(f"{series.id}: resumed after blow {state['blows_done']} from the compact "
                f"checkpoint {state['restart']}")
        else:
            lmp = engine.resume_series(campaign, series,
                                       gunzip_file(folder / state["restart"], scratch), state,
                                       threads=threads)
            say(f"{series.id}: resumed after blow {state['blows_done']}")
        try:
            done_here = 0
            floor = campaign.floor_margin_grains * campaign.material.grain_diameter_m
            while state["blows_done"] < series.blows:
                if max_blows is not None and done_here >= max_blows:
                    break
                if deadline is not None and time.time() > deadline:
                    break
                try:
                    depth = blows.blow(lmp, campaign, series, state)
                except blows.BlowFailed as err:
                    state["status"] = f"failed: {err}"
                    break
                done_here += 1
                say(f"{series.id}: blow {state['blows_done']}/{series.blows}: z = "
                    f"{depth * 1e3:.2f} mm ({state['wall_clock_s'][-1]:.0f} s)")
                if engine.tip_height(state) < floor:
                    state["status"] = (f"stopped: the tip came within "
                                       f"{campaign.floor_margin_grains:g} grains of the floor")
                    break
                checkpoint(lmp, scratch)
                write_dataset_from_states(campaign, out)
            if state["blows_done"] >= series.blows and state["status"] == "running":
                state["status"] = "finished"
        finally:
            lmp.close()
    if state["status"] != "running":
        state["restart"] = None
        for old in [*folder.glob("blow_*.restart.gz"), *folder.glob(f"blow_*{compacts.SUFFIX}")]:
            old.unlink()
    write_json_file(state_path, state)
    write_dataset_from_states(campaign, out)
    return state


def run_campaign(spec_path, out, only=None, threads: int = 1, max_blows: int | None = None,
                 hours: float | None = None, say=print) -> dict:
    """Run every series of a spec (or those named in ``only``), resuming each."""
    campaign = load_campaign(spec_path)
    out = Path(out)
    deadline = time.time() + 3600 * hours if hours else None
    chosen = [s for s in campaign.series if only is None or s.id in only]
    unknown = set(only or ()) - {s.id for s in campaign.series}
    if unknown:
        raise ValueError(f"--only: no series {sorted(unknown)} in {spec_path}")
    results = {}
    for series in chosen:
        if deadline is not None and time.time() > deadline:
            break
        results[series.id] = run_series(campaign, series, out, threads, max_blows, deadline,
                                        say)
    clean_finished_beds(campaign, out)
    return results


UEHARA_PREFACTOR = 0.14
"""Uehara et al., PRL 90, 194301 (2003): d = (0.14/mu) (rho_b/rho_g)^(1/2) D_b^(2/3) H^(1/3)."""


def uehara_depth(mu: float, ball_density: float, grain_density: float, ball_diameter: float,
                 total_drop: float) -> float:
    """Penetration depth of a ball by the published single-impact law [m]."""
    return (UEHARA_PREFACTOR / mu * math.sqrt(ball_density / grain_density)
            * ball_diameter ** (2.0 / 3.0) * total_drop ** (1.0 / 3.0))


def run_checks(spec_path, out, threads: int = 1, heights=(0.05, 0.10, 0.20),
               ball_diameter_m: float | None = None, ball_density_kg_m3: float = 7800.0,
               say=print) -> dict:
    """The bed against measured physics before it is trusted: the grains' angle of
    repose, then a steel ball dropped from three heights into a fresh copy of the
    first periodic bed, against Uehara's law with that mu. Writes ``checks.json``."""
    campaign = load_campaign(spec_path)
    out = Path(out)
    path = out / "checks.json"
    checks = json.loads(path.read_text()) if path.exists() else {}
    material = campaign.material
    if "repose" not in checks:
        say("checks: angle of repose (column collapse)")
        checks["repose"] = engine.repose_angle(material, threads=threads)
        write_json_file(path, checks)
    mu = checks["repose"]["mu"]
    say(f"checks: angle of repose {checks['repose']['angle_deg']:.1f} deg, mu = {mu:.3f}")
    name = next(n for n, b in campaign.beds.items() if b.shape == "periodic")
    bed = campaign.beds[name]
    diameter = ball_diameter_m or 8 * material.grain_diameter_m
    drops = checks.setdefault("ball_drops", {})
    info = bed_ready(campaign, name, out, threads, say)
    with tempfile.TemporaryDirectory() as scratch:
        restart = gunzip_file(out / STATE / "beds" / f"{name}.restart.gz", Path(scratch))
        for h in heights:
            key = f"{h:.3f}"
            if key in drops:
                continue
            result = engine.drop_ball(material, bed, restart, info, diameter,
                                      ball_density_kg_m3, h, threads=threads)
            result["uehara_depth_m"] = uehara_depth(mu, ball_density_kg_m3,
                                                    material.grain_density_kg_m3, diameter,
                                                    result["total_drop_m"])
            result["ratio_dem_to_uehara"] = result["depth_m"] / result["uehara_depth_m"]
            result["bed"] = name
            drops[key] = result
            write_json_file(path, checks)
            say(f"checks: ball D = {diameter * 1e3:.0f} mm from h = {h * 100:.0f} cm: depth "
                f"{result['depth_m'] * 1e3:.1f} mm, Uehara {result['uehara_depth_m'] * 1e3:.1f}"
                f" mm, ratio {result['ratio_dem_to_uehara']:.2f}")
    return checks


def packing_after_blows(campaign: Campaign, out: Path, bed_name: str, bed_restart: Path,
                        restarts: list[tuple[str, int, Path]]) -> pd.DataFrame:
    """How the blows changed the packing around the impactor: for each
    ``(series id, blow, blow_NNN.restart.gz)`` of a series in ``bed_name``, the solid
    fraction in the regions of :func:`engine.packing_near_impactor` after that blow,
    beside the pristine bed's (``bed_restart``, the bed's ``.restart.gz``) in the same
    regions at the same tip depth. One row per restart and region."""
    info = json.loads((out / STATE / "beds" / f"{bed_name}.json").read_text())
    bed, surface = campaign.beds[bed_name], info["surface_m"]
    series = {s.id: s for s in campaign.series}
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        pristine = engine.read_bodies(gunzip_file(Path(bed_restart), Path(scratch)))
        for series_id, blow, path in restarts:
            if series[series_id].bed != bed_name:
                raise ValueError(f"{series_id} is not a series of bed {bed_name}")
            x, r, kind = engine.read_bodies(gunzip_file(Path(path), Path(scratch)))
            shell = kind == engine.IMPACTOR
            tip = surface - float(np.min(x[shell, 2] - r[shell]))
            d = series[series_id].impactor_diameter_m
            after = engine.packing_near_impactor(x, r, kind, bed, surface, tip, d)
            before = engine.packing_near_impactor(*pristine, bed, surface, tip, d)
            rows += [{"experiment_id": series_id, "blow": blow, "tip_depth_m": tip,
                      "region": region, "packing": after[region],
                      "pristine_packing": before[region],
                      "change": (after[region] / before[region] - 1.0
                                 if before[region] > 0 else math.nan)} for region in after]
    return pd.DataFrame(rows)


__all__ = ["CannotResume", "SpecChanged", "bed_ready", "packing_after_blows", "provenance",
           "run_campaign", "run_checks", "run_series", "uehara_depth",
           "write_dataset_from_states"]
