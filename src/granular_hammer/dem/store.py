"""The files of a campaign folder: JSON and gzip written atomically, restart files, and
the settings a bed or series was computed with (a changed spec is refused).
"""

from __future__ import annotations

import gzip
import os
import shutil
from dataclasses import asdict
from pathlib import Path

from granular_hammer.dem.spec import BLOW_DEFAULTS, HERTZ_KEYS, Campaign

STATE = "state"


def write_json_file(path: Path, value) -> None:
    from granular_hammer.data.schema import write_json

    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, value)


def gzip_file(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".tmp")
    with open(src, "rb") as fin, gzip.open(tmp, "wb", compresslevel=6) as fout:
        shutil.copyfileobj(fin, fout)
    os.replace(tmp, dst)
    src.unlink()


def gunzip_file(src: Path, folder: Path) -> Path:
    out = folder / src.name.removesuffix(".gz")
    with gzip.open(src, "rb") as fin, open(out, "wb") as fout:
        shutil.copyfileobj(fin, fout)
    return out


def write_restart(lmp, dst: Path, scratch: Path) -> None:
    raw = scratch / "restart.bin"
    lmp.command(f"write_restart {raw}")
    gzip_file(raw, dst)


class SpecChanged(ValueError):
    """A bed or series on disk was computed with other settings than the spec's."""


class CannotResume(ValueError):
    """A running series' folder holds no restart file to resume it from."""


def material_settings(campaign: Campaign) -> dict:
    """What a prepared bed depends on: grains and contacts (a Hooke material without
    the Hertz-only keys, :data:`~granular_hammer.dem.spec.HERTZ_KEYS`: the states
    recorded before Hertz contacts existed lack them)."""
    settings = asdict(campaign.material)
    if campaign.material.contact_law == "hooke":
        for name in HERTZ_KEYS:
            del settings[name]
    return settings


def run_settings(campaign: Campaign) -> dict:
    """What a series' blows depend on: the bed's settings and the end-of-blow rule."""
    settings = {"material": material_settings(campaign),
                "max_blow_time_s": campaign.max_blow_time_s,
                "rest_speed_m_s": campaign.rest_speed_m_s,
                "relaxation_time_s": campaign.relaxation_time_s}
    if campaign.rest_check_s > 0:  # recorded only when on: older states lack the keys
        settings.update(rest_check_s=campaign.rest_check_s,
                        rest_check_every=campaign.rest_check_every)
    settings.update({name: getattr(campaign, name) for name, default in BLOW_DEFAULTS.items()
                     if getattr(campaign, name) != default})  # likewise
    if campaign.insertion == "push":  # its speed then matters, at its default too
        settings["push_speed_m_s"] = campaign.push_speed_m_s
    return settings


def check_settings(recorded: dict | None, wanted: dict, what: Path) -> None:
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


__all__ = ["STATE", "CannotResume", "SpecChanged", "check_settings", "gunzip_file", "gzip_file",
           "material_settings", "run_settings", "write_json_file", "write_restart"]
