"""A series in the engine: the impactor's shell put into a bed, a series opened from
a restart file or a compact checkpoint, its state between blows.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from granular_hammer.dem.blow import impact_velocity
from granular_hammer.dem.lammps import (
    GRAIN,
    GRAVITY,
    IMPACTOR,
    axis_offsets,
    bed_centre,
    common_setup,
    create_bed_box,
    new_instance,
    read_restart,
    settle,
    sphere_arrays,
)
from granular_hammer.dem.spec import Bed, Campaign, Material, Series

SHELL_FRACTION = 0.7
"""Shell spheres of the impactor, in mean grain diameters (closer than a grain fits)."""
SHELL_SPACING = 0.8
"""Distance between neighbouring shell spheres, in shell-sphere diameters."""
CONE_HALF_ANGLE = math.radians(30.0)  # the paper's 60-degree conical head


def impactor_shell(series: Series, material: Material, tip_z: float, length: float):
    """Centres and diameter of the spheres of the impactor's shell: a cylinder of
    diameter d ending in a 60-degree cone whose lowest point is at ``tip_z``.

    The shell spheres (``SHELL_FRACTION`` grain diameters) touch the outer surface
    from inside; the lowest sphere is inscribed in the cone, so the body's lowest
    point (the tip, whose depth is recorded) is that sphere's bottom."""
    a = 0.5 * SHELL_FRACTION * material.grain_diameter_m  # shell sphere radius
    step = SHELL_SPACING * 2 * a
    radius = 0.5 * series.impactor_diameter_m
    apex_to_centre = a / math.sin(CONE_HALF_ANGLE)  # inscribed sphere's centre
    apex = tip_z + a - apex_to_centre  # where the sharp cone's apex would be
    cone_height = radius / math.tan(CONE_HALF_ANGLE)
    points = [(0.0, 0.0, apex + apex_to_centre)]
    # Cone rings: centres at a distance a inside the cone surface.
    s = apex_to_centre + step
    k = 0
    while True:
        u = s  # height of the centre above the apex, along the axis
        ring = u * math.tan(CONE_HALF_ANGLE) - a / math.cos(CONE_HALF_ANGLE)
        if u >= cone_height or ring > radius - a:
            break
        if ring > 0.5 * a:
            n = max(3, math.ceil(2 * math.pi * ring / step))
            phase = 0.5 * (k % 2) * 2 * math.pi / n
            for j in range(n):
                t = phase + 2 * math.pi * j / n
                points.append((ring * math.cos(t), ring * math.sin(t), apex + u))
            k += 1
        s += step * math.cos(CONE_HALF_ANGLE)
    # Cylinder rings from the cone's top up to the body's top.
    ring = radius - a
    n = max(6, math.ceil(2 * math.pi * ring / step))
    z = apex + cone_height
    while z < tip_z + length:
        phase = 0.5 * (k % 2) * 2 * math.pi / n
        for j in range(n):
            t = phase + 2 * math.pi * j / n
            points.append((ring * math.cos(t), ring * math.sin(t), z))
        k += 1
        z += step
    return np.asarray(points), 2 * a


def open_restart(restart: Path, bed: Bed, material: Material, top: float, log, threads):
    lmp = read_restart(restart, log, threads)
    series_setup(lmp, bed, material, top)
    return lmp


def series_setup(lmp, bed: Bed, material: Material, top: float) -> None:
    """Contacts, walls, gravity, groups and the impactor's variables of a series."""
    common_setup(lmp, bed, material, material.friction, top)
    lmp.command(f"group grains type {GRAIN}")
    lmp.command(f"group imp type {IMPACTOR}")
    lmp.command("fix integrate grains nve/sphere")
    lmp.command("thermo_style custom step atoms ke")
    lmp.command("thermo 100000")
    lmp.command("variable vz equal vcm(imp,z)")
    lmp.command("variable zc equal xcm(imp,z)")
    lmp.command("variable fz equal fcm(imp,z)")
    # the shell's own spheres overlap: their forces on each other cancel in the rigid
    # body's sum, so they are not computed
    lmp.command(f"neigh_modify exclude type {IMPACTOR} {IMPACTOR}")


class SeriesState(dict):
    """What a series has done so far (a JSON object on disk, rewritten per blow)."""


def start_height(lmp, bed: Bed, series: Series, material: Material, surface: float) -> float:
    """Where a pushed impactor's tip starts: a tenth of a grain above the highest grain
    within a grain of its footprint (so that its shell overlaps none), and at least at
    the measured surface."""
    x, r, kind = sphere_arrays(lmp)
    grain = kind == GRAIN
    dx, dy = axis_offsets(x[grain], bed)
    near = np.hypot(dx, dy) < 0.5 * series.impactor_diameter_m + material.grain_diameter_max_m
    top = float(np.max(x[grain][near, 2] + r[grain][near])) if np.any(near) else surface
    return max(top, surface) + 0.1 * material.grain_diameter_m


def start_series(campaign: Campaign, series: Series, bed_restart: Path, bed_info: dict,
                 log: Path | None = None, threads: int = 1):
    """Open the bed, put the impactor in with its tip ``initial_depth_m`` below the
    measured free surface, let the grains settle around the held impactor, and return
    ``(lmp, state)`` ready for the first blow.

    The spec's ``insertion`` says how it goes in: ``"delete"``, created in place with
    the grains in its way removed (the first campaigns: about 600 grains where its
    volume holds about 440, which loosens the bed around it); ``"push"``, created with
    its tip just above the grains under it (:func:`start_height`) and driven down at a
    constant ``push_speed_m_s`` to z0 (prescribed motion, the grains pushed aside by
    contact), no grain removed."""
    material, bed = campaign.material, campaign.beds[series.bed]
    top = bed_info["box_top_m"]
    lmp = open_restart(bed_restart, bed, material, top, log, threads)
    surface = bed_info["surface_m"]
    tip = surface - series.initial_depth_m
    length = surface - tip + 0.5 * (top - surface)
    push = campaign.insertion == "push"
    start = start_height(lmp, bed, series, material, surface) if push else tip
    if start + length >= top:
        raise ValueError(f"series {series.id!r}: the impactor pushed in from above the "
                         f"surface would reach the box's top ({top:.4g} m)")
    points, diameter = impactor_shell(series, material, start, length)
    cx, cy = bed_centre(bed)
    points[:, 0] += cx
    points[:, 1] += cy
    before = lmp.get_natoms()
    if not push:
        radius = 0.5 * series.impactor_diameter_m
        cone = radius / math.tan(CONE_HALF_ANGLE)
        apex = points[0, 2] - 0.5 * diameter / math.sin(CONE_HALF_ANGLE)
        lmp.command(f"region inside_cyl cylinder z {cx} {cy} {radius} {apex + cone} {top} "
                    "units box")
        lmp.command(f"region inside_cone cone z {cx} {cy} 0 {radius} {apex} {apex + cone} "
                    "units box")
        lmp.command("region inside union 2 inside_cyl inside_cone")
        lmp.command("delete_atoms region inside compress no")
    n = len(points)
    lmp.create_atoms(n, None, [IMPACTOR] * n, points.ravel().tolist())
    lmp.command(f"group imp type {IMPACTOR}")
    lmp.command(f"group grains type {GRAIN}")
    lmp.command(f"set group imp diameter {diameter:.8g}")
    lmp.command(f"set group imp mass {(series.impactor_mass_kg + series.hammer_mass_kg) / n:.8g}")
    cutoff = 0.5 * material.grain_diameter_max_m + 0.5 * diameter
    lmp.command(f"delete_atoms overlap {cutoff:.8g} grains imp compress no")
    removed = before + n - lmp.get_natoms()
    push_s = 0.0
    if push:  # prescribed motion: the shell goes down whatever the grains' force on it
        dt = material.contact()["time_step"]
        steps = max(1, round((start - tip) / campaign.push_speed_m_s / dt))
        lmp.command(f"fix push imp move linear 0.0 0.0 {-campaign.push_speed_m_s:.10g} "
                    "units box")
        lmp.command(f"run {steps}")
        lmp.command("unfix push")
        lmp.command("velocity imp set 0.0 0.0 0.0 units box")
        push_s = steps * dt
        tip = start - campaign.push_speed_m_s * push_s  # where it stopped (to a step)
    # The grains settle around the held impactor (not integrated: it does not move).
    settle(lmp, material, 0.005, 0.05, 1e-5 * material.grain_density_kg_m3 * math.pi / 6
            * material.grain_diameter_m**3 * GRAVITY * material.grain_diameter_m)
    xcm = float(lmp.extract_variable("zc"))
    state = SeriesState(
        series=series.id, bed=series.bed, blows_done=0, depths_m=[], blow_seconds=[],
        wall_clock_s=[], steps=[], status="running", surface_m=surface, tip0_z_m=tip,
        xcm0_z_m=xcm, grains_removed=int(removed), impactor_spheres=n,
        impactor_sphere_diameter_m=diameter, impactor_length_m=length,
        impact_velocity_m_s=impact_velocity(series), box_top_m=top)
    if push:  # recorded only then: the states written before it lack the keys
        state.update(insertion="push", push_seconds=push_s, push_start_m=start)
    return lmp, state


def resume_series(campaign: Campaign, series: Series, restart: Path, state: SeriesState,
                  log: Path | None = None, threads: int = 1):
    """Open a series' restart file written after its last blow."""
    bed = campaign.beds[series.bed]
    return open_restart(restart, bed, campaign.material, state["box_top_m"], log, threads)


def open_compact(campaign: Campaign, series: Series, path: Path, state: SeriesState,
                 log: Path | None = None, threads: int = 1):
    """Open a series from a compact checkpoint (:mod:`granular_hammer.dem.checkpoint`)
    written after a blow: the box, the spheres with their masses, and the series'
    settings, as :func:`resume_series` opens a restart file."""
    from granular_hammer.dem import checkpoint

    material, bed = campaign.material, campaign.beds[series.bed]
    arrays = checkpoint.load(path)
    lmp = new_instance(log, threads)
    try:
        create_bed_box(lmp, bed, material, state["box_top_m"])
        checkpoint.create(lmp, arrays)
        series_setup(lmp, bed, material, state["box_top_m"])
    except BaseException:
        lmp.close()
        raise
    return lmp


def tip_height(state: SeriesState) -> float:
    """Height of the tip above the floor after the last blow."""
    depth = state["depths_m"][-1] if state["depths_m"] else state["surface_m"] - state[
        "tip0_z_m"]
    return state["surface_m"] - depth


__all__ = ["CONE_HALF_ANGLE", "SHELL_FRACTION", "SHELL_SPACING", "SeriesState", "impactor_shell",
           "open_compact", "open_restart", "resume_series", "series_setup",
           "start_height", "start_series", "tip_height"]
