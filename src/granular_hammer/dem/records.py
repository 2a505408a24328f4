"""What a campaign folder says of itself: the data set written from the series'
states and ``provenance.json`` (engine, material, contacts, beds, rest rule, cost).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import pandas as pd

from granular_hammer.dem import blow as blows
from granular_hammer.dem import engine
from granular_hammer.dem.spec import Campaign
from granular_hammer.dem.store import STATE, material_settings, write_json_file


def series_states(campaign: Campaign, out: Path) -> dict:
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

    states = series_states(campaign, out)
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
    write_json_file(out / "provenance.json", provenance(campaign, states))
    return out


def contact_description(material) -> str:
    """The contact law in words, for a data set's provenance."""
    if material.contact_law == "hertz":
        return ("Hertz-Mindlin (LAMMPS pair granular: hertz/material E, restitution, nu; "
                "tangential mindlin, its stiffness from E and nu; damping "
                "coeff_restitution, the normal restitution at every speed), Coulomb "
                "friction; same law against the floor and the container wall; gravity on "
                "all bodies")
    if material.contact_law == "hertz_viscoelastic":
        return ("viscoelastic Hertz-Mindlin (LAMMPS gran/hertz/history: k_n = 4/3 E*, k_t = 8 "
                "G*, the normal and tangential damping both times sqrt(R* delta), set for "
                "the restitution of two mean grains at the reference speed, lower above "
                "it and higher below), Coulomb friction; same law against the floor and the "
                "container wall; gravity on all bodies")
    return ("linear spring-dashpot with history (LAMMPS gran/hooke/history), k_t = 2/7 k_n, "
            "gamma_t = gamma_n / 2, Coulomb friction; same law against the floor and the "
            "container wall; gravity on all bodies")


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
        "material": material_settings(campaign),
        "contact": material.contact(),
        "contact_model": contact_description(material),
        "impactor": "rigid shell of spheres: cylinder with a 60-degree conical tip, moves "
                    "vertically only; mass m_0 + m_i during and between blows; each blow "
                    "sets its velocity to v_i = sqrt(2 g h) m_i / (m_0 + m_i)",
        "depth": "tip (lowest point of the body) below the bed's free surface measured "
                 "before the impactor went in, once impactor and grains are at rest",
        "rest": {"speed_m_s": campaign.rest_speed_m_s, "max_blow_s": campaign.max_blow_time_s,
                 "relaxation": rest_rule(campaign)},
        "beds": beds,
        "series": {sid: {k: v for k, v in s.items() if k not in ("depths_m", "bed_info")}
                   for sid, s in states.items()},
        "cost": {"wall_clock_s": sum(sum(s["wall_clock_s"]) for s in states.values())
                 + sum(b.get("measured", {}).get("wall_clock_s", 0.0) for b in beds.values()),
                 "blows": sum(s["blows_done"] for s in states.values())},
    }


def rest_rule(campaign: Campaign) -> str:
    still = (f"until the impactor's height spanned less than {blows.STILL_DISPLACEMENT} m "
             f"over each of two consecutive {blows.STILL_WINDOW} s windows with its speed "
             "below speed_m_s")
    if campaign.end_after_stop_s > 0:
        still = (f"{campaign.end_after_stop_s} s after the impactor first stops going "
                 f"down if its speed is then below speed_m_s, else {still}")
    if campaign.relaxation_time_s > 0:
        return ("after the impactor first stops going down, a viscous drag on every body "
                f"(damping time {campaign.relaxation_time_s} s) {still}")
    return f"no drag: the grains' own dissipation (restitution, friction) {still}"


__all__ = ["provenance", "rest_rule", "series_states", "write_dataset_from_states"]
