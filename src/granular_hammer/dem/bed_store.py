"""The prepared beds of a campaign folder: poured once (saved every 10 minutes,
resumable), settled again under other contacts where a spec asks, reused by every
series in them, dropped once all of them have finished.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from granular_hammer.dem import checkpoint as compacts
from granular_hammer.dem import engine
from granular_hammer.dem.records import series_states
from granular_hammer.dem.spec import Campaign
from granular_hammer.dem.store import (
    STATE,
    check_settings,
    gunzip_file,
    gzip_file,
    material_settings,
    write_json_file,
    write_restart,
)


def bed_geometry(bed) -> dict:
    """What a prepared bed's shape and preparation depend on (``resettle_from`` only
    where it is set: beds recorded before it existed have no such key)."""
    geometry = asdict(bed)
    if not geometry["resettle_from"]:
        del geometry["resettle_from"]
    return geometry


def resettle_source(campaign: Campaign, bed, scratch: Path) -> tuple[Path, dict]:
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
    return gunzip_file(source, scratch), {"phase": "settle", "poured_s": info["simulated_s"],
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
            check_settings(info.get("settings"), material_settings(campaign), info_path)
            check_settings(info.get("geometry"), bed_geometry(campaign.beds[name]), info_path)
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
        return prepare(campaign, name, info_path, restart, threads, say)
    finally:
        lock.unlink(missing_ok=True)


def saved_pours(folder: Path, name: str) -> list[tuple[int, Path, Path]]:
    """A pour's saves, newest first: (number, restart or compact save, progress) where
    both exist; the restart where both kinds are there (a checkout holds the compact
    only: the restart stays out of git)."""
    found = []
    for progress in folder.glob(f"{name}.pour_[0-9][0-9][0-9].json"):
        number = int(progress.name[len(name) + 6:len(name) + 9])
        for suffix in (".restart.gz", compacts.SUFFIX):
            saved = folder / f"{name}.pour_{number:03d}{suffix}"
            if saved.exists():
                found.append((number, saved, progress))
                break
    return sorted(found, reverse=True)


def _save_files(folder: Path, name: str) -> list[Path]:
    """Every file of the pour's saves: progress, restart and compact save."""
    return [path for pattern in (".json", ".restart.gz", compacts.SUFFIX)
            for path in folder.glob(f"{name}.pour_[0-9][0-9][0-9]{pattern}")]


def prepare(campaign, name, info_path, restart, threads, say,
             checkpoint_every_s: float = 600.0) -> dict:
    """Pour the bed, saving the pour every ``checkpoint_every_s`` of wall clock as
    ``<bed>.pour_NNN.restart.gz`` and ``<bed>.pour_NNN.compact.npz`` (the spheres
    alone, :mod:`granular_hammer.dem.checkpoint`: small enough to commit) with its
    progress in ``<bed>.pour_NNN.json`` (the saves first, then their progress, then
    the older saves removed), and resuming from the newest complete save when one
    exists (its restart, else its compact save). A checkout of a progress commit
    may hold newer progress files than restarts: the newest pair that is complete
    is the one used."""
    bed = campaign.beds[name]
    folder = restart.parent
    settings = material_settings(campaign)
    geometry = bed_geometry(bed)
    saves = saved_pours(folder, name)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        resume = None
        if saves:
            number, saved, progress_path = saves[0]
            progress = json.loads(progress_path.read_text())
            check_settings(progress.get("settings"), settings, progress_path)
            check_settings(progress.get("bed"), geometry, progress_path)
            resume = ((saved if saved.name.endswith(compacts.SUFFIX)
                       else gunzip_file(saved, scratch)), progress)
            say(f"bed {name}: pour resumed from save {number} ({progress['phase']}, "
                f"{progress['poured_s'] + progress['settled_s']:.2f} s simulated, "
                f"{progress['wall_clock_s']:.0f} s so far)")
        elif bed.resettle_from:
            number = 0
            resume = resettle_source(campaign, bed, scratch)
            say(f"bed {name}: settling {bed.resettle_from} again under this spec's contacts")
        else:
            number = 0
            say(f"bed {name}: pouring and settling ({bed.shape}, {bed.width_m * 1e3:.0f} mm "
                f"wide, {bed.height_m * 1e3:.0f} mm high, seed {bed.seed})")

        def checkpoint(lmp, progress):
            nonlocal number
            number += 1
            stem = f"{name}.pour_{number:03d}"
            write_restart(lmp, folder / f"{stem}.restart.gz", scratch)
            # and a compact one (about 1 MB for the tube, what git keeps: a settling
            # under stiff contacts outlasts a session, and its restart file does not)
            compacts.save(lmp, folder / f"{stem}{compacts.SUFFIX}")
            write_json_file(folder / f"{stem}.json", {**progress, "settings": settings,
                                                  "bed": geometry})
            for old in _save_files(folder, name):
                if not old.name.startswith(f"{stem}."):
                    old.unlink()
            say(f"bed {name}: pour saved ({progress['phase']}, "
                f"{progress['poured_s'] + progress['settled_s']:.2f} s simulated)")

        raw = scratch / "bed.restart"
        info = engine.prepare_bed(campaign.material, bed, raw, threads=threads,
                                  checkpoint=checkpoint, checkpoint_every_s=checkpoint_every_s,
                                  resume=resume)
        restart.parent.mkdir(parents=True, exist_ok=True)
        gzip_file(raw, restart)
    info["settings"] = settings
    info["geometry"] = geometry
    write_json_file(info_path, info)
    for stale in _save_files(folder, name):
        stale.unlink()
    say(f"bed {name}: {info['grains']} grains, packing fraction {info['packing_fraction']:.3f}, "
        f"surface at {info['surface_m'] * 1e3:.1f} mm, {info['wall_clock_s']:.0f} s")
    return info


def clean_finished_beds(campaign: Campaign, out: Path) -> None:
    states = series_states(campaign, out)
    for name in campaign.beds:
        users = [s.id for s in campaign.series if s.bed == name]
        if users and all(states.get(u, {}).get("status", "running") != "running"
                         for u in users):
            path = out / STATE / "beds" / f"{name}.restart.gz"
            if path.exists():
                path.unlink()


__all__ = ["bed_geometry", "bed_ready", "clean_finished_beds", "prepare", "resettle_source",
           "saved_pours"]
