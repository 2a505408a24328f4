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

Every blow rewrites the series' state, its restart file and the data set, each
atomically (a temporary file, then a rename), so a run stopped at any moment
resumes from its last completed blow; a finished series keeps its state and drops
its restart. Bed restarts are kept until every series in the bed has finished.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from granular_hammer.dem import blow as blows
from granular_hammer.dem import checkpoint as compacts
from granular_hammer.dem import engine
from granular_hammer.dem.spec import Campaign, Series, load_campaign

STATE = "state"


def _write_json(path: Path, value) -> None:
    from granular_hammer.data.schema import write_json

    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, value)


def _gzip(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    with open(src, "rb") as fin, gzip.open(tmp, "wb", compresslevel=6) as fout:
        shutil.copyfileobj(fin, fout)
    os.replace(tmp, dst)
    src.unlink()


def _gunzip(src: Path, folder: Path) -> Path:
    out = folder / src.name.removesuffix(".gz")
    with gzip.open(src, "rb") as fin, open(out, "wb") as fout:
        shutil.copyfileobj(fin, fout)
    return out


def _write_restart(lmp, dst: Path, scratch: Path) -> None:
    raw = scratch / "restart.bin"
    lmp.command(f"write_restart {raw}")
    _gzip(raw, dst)


class SpecChanged(ValueError):
    """A bed or series on disk was computed with other settings than the spec's."""


class CannotResume(ValueError):
    """A running series' folder holds no restart file to resume it from."""


def material_settings(campaign: Campaign) -> dict:
    """What a prepared bed depends on: grains and contacts."""
    return asdict(campaign.material)


def run_settings(campaign: Campaign) -> dict:
    """What a series' blows depend on: the bed's settings and the end-of-blow rule."""
    settings = {"material": material_settings(campaign),
                "max_blow_time_s": campaign.max_blow_time_s,
                "rest_speed_m_s": campaign.rest_speed_m_s,
                "relaxation_time_s": campaign.relaxation_time_s}
    if campaign.rest_check_s > 0:  # recorded only when on: older states lack the keys
        settings.update(rest_check_s=campaign.rest_check_s,
                        rest_check_every=campaign.rest_check_every)
    return settings


def _check_settings(recorded: dict | None, wanted: dict, what: Path) -> None:
    if recorded is None:  # written before settings were recorded: nothing to compare
        return
    changed = _differences(recorded, wanted)
    if changed:
        raise SpecChanged(
            f"{what} was computed with other settings than the spec's ({'; '.join(changed)}): "
            "resuming would mix two models in one series. Use another --out folder, or "
            "delete that state to recompute it.")


def _differences(recorded, wanted, prefix=""):
    if isinstance(recorded, dict) and isinstance(wanted, dict):
        out = []
        for key in sorted(set(recorded) | set(wanted)):
            out += _differences(recorded.get(key), wanted.get(key), f"{prefix}{key}.")
        return out
    if recorded != wanted:
        return [f"{prefix.rstrip('.')} {recorded} -> {wanted}"]
    return []


def bed_geometry(bed) -> dict:
    """What a prepared bed's shape and preparation depend on (``resettle_from`` only
    where it is set: beds recorded before it existed have no such key)."""
    geometry = asdict(bed)
    if not geometry["resettle_from"]:
        del geometry["resettle_from"]
    return geometry


def _resettle_source(campaign: Campaign, bed, scratch: Path) -> tuple[Path, dict]:
    """The prepared bed that ``bed.resettle_from`` names (relative to the spec), as a
    restart to settle again, and the progress that makes :func:`engine.prepare_bed`
    do only that: the settling under this spec's contacts."""
    source = Path(bed.resettle_from)
    if not source.is_absolute():
        source = Path(campaign.source).parent / source
    info_path = source.with_name(source.name.removesuffix(".restart.gz") + ".json")
    if not source.exists() or not info_path.exists():
        raise FileNotFoundError(f"bed {bed.name!r}: resettle_from {bed.resettle_from!r} needs "
                                f"{source} and {info_path}")
    info = json.loads(info_path.read_text())
    return _gunzip(source, scratch), {"phase": "settle", "poured_s": info["simulated_s"],
                                      "settled_s": 0.0, "wall_clock_s": 0.0,
                                      "box_top_m": info["box_top_m"],
                                      "resettled_from": {"bed": str(bed.resettle_from),
                                                         "settings": info.get("settings"),
                                                         "surface_m": info["surface_m"]}}


def bed_ready(campaign: Campaign, name: str, out: Path, threads: int, say) -> dict:
    """The bed's measurements, preparing (pouring, settling) it first if needed.
    A bed prepared with other grains or contacts than the spec's is refused."""
    info_path = out / STATE / "beds" / f"{name}.json"
    restart = out / STATE / "beds" / f"{name}.restart.gz"
    lock = out / STATE / "beds" / f"{name}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    while True:  # another process (say --checks beside the campaign) may be pouring it
        if info_path.exists():
            info = json.loads(info_path.read_text())
            _check_settings(info.get("settings"), material_settings(campaign), info_path)
            _check_settings(info.get("geometry"), bed_geometry(campaign.beds[name]), info_path)
            if restart.exists():
                return info
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
            break
        except FileExistsError:
            owner = lock.read_text().strip()
            if owner.isdigit() and not Path(f"/proc/{owner}").exists():
                lock.unlink(missing_ok=True)  # left by a process that was stopped
                continue
            time.sleep(5)
    try:
        return _prepare(campaign, name, info_path, restart, threads, say)
    finally:
        lock.unlink(missing_ok=True)


def _saved_pours(folder: Path, name: str) -> list[tuple[int, Path, Path]]:
    """A pour's saves, newest first: (number, restart, progress) where both exist."""
    found = []
    for progress in folder.glob(f"{name}.pour_[0-9][0-9][0-9].json"):
        number = int(progress.name[len(name) + 6:len(name) + 9])
        restart = folder / f"{name}.pour_{number:03d}.restart.gz"
        if restart.exists():
            found.append((number, restart, progress))
    return sorted(found, reverse=True)


def _prepare(campaign, name, info_path, restart, threads, say,
             checkpoint_every_s: float = 600.0) -> dict:
    """Pour the bed, saving the pour every ``checkpoint_every_s`` of wall clock as
    ``<bed>.pour_NNN.restart.gz`` with its progress in ``<bed>.pour_NNN.json`` (the
    restart first, then its progress, then the older saves removed), and resuming
    from the newest complete save when one exists. A checkout of a progress commit
    may hold newer progress files than restarts: the newest pair that is complete
    is the one used."""
    bed = campaign.beds[name]
    folder = restart.parent
    settings = material_settings(campaign)
    geometry = bed_geometry(bed)
    saves = _saved_pours(folder, name)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        resume = None
        if saves:
            number, saved, progress_path = saves[0]
            progress = json.loads(progress_path.read_text())
            _check_settings(progress.get("settings"), settings, progress_path)
            _check_settings(progress.get("bed"), geometry, progress_path)
            resume = (_gunzip(saved, scratch), progress)
            say(f"bed {name}: pour resumed from save {number} ({progress['phase']}, "
                f"{progress['poured_s'] + progress['settled_s']:.2f} s simulated, "
                f"{progress['wall_clock_s']:.0f} s so far)")
        elif bed.resettle_from:
            number = 0
            resume = _resettle_source(campaign, bed, scratch)
            say(f"bed {name}: settling {bed.resettle_from} again under this spec's contacts")
        else:
            number = 0
            say(f"bed {name}: pouring and settling ({bed.shape}, {bed.width_m * 1e3:.0f} mm "
                f"wide, {bed.height_m * 1e3:.0f} mm high, seed {bed.seed})")

        def checkpoint(lmp, progress):
            nonlocal number
            number += 1
            stem = f"{name}.pour_{number:03d}"
            _write_restart(lmp, folder / f"{stem}.restart.gz", scratch)
            _write_json(folder / f"{stem}.json", {**progress, "settings": settings,
                                                  "bed": geometry})
            for _, old_restart, old_progress in _saved_pours(folder, name):
                if old_restart.name != f"{stem}.restart.gz":
                    old_restart.unlink()
                    old_progress.unlink()
            say(f"bed {name}: pour saved ({progress['phase']}, "
                f"{progress['poured_s'] + progress['settled_s']:.2f} s simulated)")

        raw = scratch / "bed.restart"
        info = engine.prepare_bed(campaign.material, bed, raw, threads=threads,
                                  checkpoint=checkpoint, checkpoint_every_s=checkpoint_every_s,
                                  resume=resume)
        restart.parent.mkdir(parents=True, exist_ok=True)
        _gzip(raw, restart)
    info["settings"] = settings
    info["geometry"] = geometry
    _write_json(info_path, info)
    for stale in [*folder.glob(f"{name}.pour_[0-9][0-9][0-9].json"),
                  *folder.glob(f"{name}.pour_[0-9][0-9][0-9].restart.gz")]:
        stale.unlink()
    say(f"bed {name}: {info['grains']} grains, packing fraction {info['packing_fraction']:.3f}, "
        f"surface at {info['surface_m'] * 1e3:.1f} mm, {info['wall_clock_s']:.0f} s")
    return info


def _rewind_to_restart(state: dict, folder: Path, say) -> None:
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
        _check_settings(state.get("settings"), run_settings(campaign), state_path)
        if state["status"] != "running":
            return state
        _rewind_to_restart(state, folder, say)
    # a series under way resumes from its own files: its bed is needed only to start it
    bed_info = bed_ready(campaign, series.bed, out, threads, say) if state is None else None

    def checkpoint(lmp, scratch):
        # restart first, then the state that names it, then the older restarts: a
        # stop at any point leaves a state whose restart file exists and matches it
        # (and a compact checkpoint of the same blow, the one a later checkout of a
        # commit resumes from)
        name = f"blow_{state['blows_done']:03d}.restart.gz"
        compact = compacts.name(state["blows_done"])
        _write_restart(lmp, folder / name, scratch)
        compacts.save(lmp, folder / compact)
        state["restart"] = name
        _write_json(state_path, state)
        for old in [*folder.glob("blow_*.restart.gz"), *folder.glob(f"blow_*{compacts.SUFFIX}")]:
            if old.name not in (name, compact):
                old.unlink()

    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        if state is None:
            bed_restart = _gunzip(out / STATE / "beds" / f"{series.bed}.restart.gz", scratch)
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
                                       _gunzip(folder / state["restart"], scratch), state,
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
    _write_json(state_path, state)
    write_dataset_from_states(campaign, out)
    return state


def _states(campaign: Campaign, out: Path) -> dict:
    found = {}
    for series in campaign.series:
        path = out / STATE / series.id / "state.json"
        if path.exists():
            found[series.id] = json.loads(path.read_text())
    return found


def write_dataset_from_states(campaign: Campaign, out: Path) -> Path:
    """``experiments.csv``, ``impacts.csv`` and ``provenance.json`` from every
    series' state (series without a blow yet are left out)."""
    from granular_hammer.data.schema import Dataset, write_dataset

    states = _states(campaign, out)
    material = campaign.material
    rows, impacts = [], []
    for series in campaign.series:
        state = states.get(series.id)
        if not state or not state["depths_m"]:
            continue
        bed = campaign.beds[series.bed]
        phi = state["bed_info"]["packing_fraction"]
        rows.append({
            "experiment_id": series.id,
            "impactor_diameter_m": series.impactor_diameter_m,
            "impactor_mass_kg": series.impactor_mass_kg,
            "hammer_mass_kg": series.hammer_mass_kg,
            "drop_height_m": series.drop_height_m,
            "bulk_density_kg_m3": phi * material.grain_density_kg_m3,
            "container_diameter_m": (bed.container_diameter_m
                                     if math.isfinite(bed.container_diameter_m) else math.nan),
            "initial_depth_m": state["surface_m"] - state["tip0_z_m"],
            "grain_material": "DEM spheres (glass-like)",
            "grain_diameter_m": material.grain_diameter_m,
        })
        impacts += [{"experiment_id": series.id, "impact": k + 1, "depth_m": z}
                    for k, z in enumerate(state["depths_m"])]
    out.mkdir(parents=True, exist_ok=True)
    if rows:
        write_dataset(Dataset(pd.DataFrame(rows), pd.DataFrame(impacts), str(out)), out)
    _write_json(out / "provenance.json", provenance(campaign, states))
    return out


def provenance(campaign: Campaign, states: dict) -> dict:
    material = campaign.material
    beds = {}
    for name, bed in campaign.beds.items():
        beds[name] = {**asdict(bed)}
    for state in states.values():
        beds[state["bed"]]["measured"] = state["bed_info"]
    try:
        version = engine.engine_version()
    except engine.DemUnavailable:
        version = "unavailable"
    return {
        "what": "virtual experiments: discrete-element simulations, not measurements",
        "engine": version,
        "spec": campaign.source,
        "material": asdict(material),
        "contact": material.contact(),
        "contact_model": "linear spring-dashpot with history (LAMMPS gran/hooke/history), "
                         "k_t = 2/7 k_n, gamma_t = gamma_n / 2, Coulomb friction; same law "
                         "against the floor and the container wall; gravity on all bodies",
        "impactor": "rigid shell of spheres: cylinder with a 60-degree conical tip, moves "
                    "vertically only; mass m_0 + m_i during and between blows; each blow "
                    "sets its velocity to v_i = sqrt(2 g h) m_i / (m_0 + m_i)",
        "depth": "tip (lowest point of the body) below the bed's free surface measured "
                 "before the impactor went in, once impactor and grains are at rest",
        "rest": {"speed_m_s": campaign.rest_speed_m_s, "max_blow_s": campaign.max_blow_time_s,
                 "relaxation": _rest_rule(campaign)},
        "beds": beds,
        "series": {sid: {k: v for k, v in s.items() if k not in ("depths_m", "bed_info")}
                   for sid, s in states.items()},
        "cost": {"wall_clock_s": sum(sum(s["wall_clock_s"]) for s in states.values())
                 + sum(b.get("measured", {}).get("wall_clock_s", 0.0) for b in beds.values()),
                 "blows": sum(s["blows_done"] for s in states.values())},
    }


def _rest_rule(campaign: Campaign) -> str:
    still = (f"until the impactor's height spanned less than {blows.STILL_DISPLACEMENT} m "
             f"over each of two consecutive {blows.STILL_WINDOW} s windows with its speed "
             "below speed_m_s")
    if campaign.relaxation_time_s > 0:
        return ("after the impactor first stops going down, a viscous drag on every body "
                f"(damping time {campaign.relaxation_time_s} s) {still}")
    return f"no drag: the grains' own dissipation (restitution, friction) {still}"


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
    _clean_finished_beds(campaign, out)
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
        _write_json(path, checks)
    mu = checks["repose"]["mu"]
    say(f"checks: angle of repose {checks['repose']['angle_deg']:.1f} deg, mu = {mu:.3f}")
    name = next(n for n, b in campaign.beds.items() if b.shape == "periodic")
    bed = campaign.beds[name]
    diameter = ball_diameter_m or 8 * material.grain_diameter_m
    drops = checks.setdefault("ball_drops", {})
    info = bed_ready(campaign, name, out, threads, say)
    with tempfile.TemporaryDirectory() as scratch:
        restart = _gunzip(out / STATE / "beds" / f"{name}.restart.gz", Path(scratch))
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
            _write_json(path, checks)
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
        pristine = engine.read_bodies(_gunzip(Path(bed_restart), Path(scratch)))
        for series_id, blow, path in restarts:
            if series[series_id].bed != bed_name:
                raise ValueError(f"{series_id} is not a series of bed {bed_name}")
            x, r, kind = engine.read_bodies(_gunzip(Path(path), Path(scratch)))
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


def _clean_finished_beds(campaign: Campaign, out: Path) -> None:
    states = _states(campaign, out)
    for name in campaign.beds:
        users = [s.id for s in campaign.series if s.bed == name]
        if users and all(states.get(u, {}).get("status", "running") != "running"
                         for u in users):
            path = out / STATE / "beds" / f"{name}.restart.gz"
            if path.exists():
                path.unlink()


__all__ = ["CannotResume", "SpecChanged", "bed_ready", "packing_after_blows", "provenance",
           "run_campaign", "run_checks", "run_series", "uehara_depth",
           "write_dataset_from_states"]
