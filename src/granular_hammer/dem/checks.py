"""Checks of the bed against measured physics: the angle of repose and a ball dropped
into the bed (Uehara et al.'s law).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from granular_hammer.dem.lammps import (
    GRAIN,
    GRAVITY,
    IMPACTOR,
    bed_centre,
    new_instance,
    pair_commands,
    settle,
    sphere_arrays,
    start_session,
    wall_model,
)
from granular_hammer.dem.series import open_restart
from granular_hammer.dem.spec import Bed, Material


def drop_ball(material: Material, bed: Bed, bed_restart: Path, bed_info: dict,
              ball_diameter_m: float, ball_density_kg_m3: float, drop_height_m: float,
              threads: int = 1, max_time_s: float = 0.5) -> dict:
    """A single sphere dropped from ``drop_height_m`` (its bottom above the free
    surface) into the bed; returns its penetration depth (bottom below the free
    surface at rest) and the total drop ``H = h + depth`` (Uehara et al. 2003)."""
    top = bed_info["box_top_m"]
    lmp = open_restart(bed_restart, bed, material, top, None, threads)
    try:
        lmp.command(f"neighbor {0.3 * material.grain_diameter_max_m} multi")
        lmp.command("comm_modify mode multi vel yes")
        surface = bed_info["surface_m"]
        radius = 0.5 * ball_diameter_m
        cx, cy = bed_centre(bed)
        z = surface + radius + 0.5 * material.grain_diameter_m
        lmp.create_atoms(1, None, [IMPACTOR], [cx, cy, z])
        lmp.command(f"group imp type {IMPACTOR}")
        lmp.command(f"set group imp diameter {ball_diameter_m}")
        lmp.command(f"set group imp density {ball_density_kg_m3}")
        # Free fall from h is done analytically: the ball starts just above the
        # surface with the speed of that fall.
        speed = math.sqrt(2 * GRAVITY * drop_height_m)
        lmp.command(f"velocity imp set 0 0 {-speed:.10g} units box")
        lmp.command("fix ball imp nve/sphere")
        dt = material.contact()["time_step"]
        chunk = max(1, int(1e-3 / dt))
        steps, calm = 0, 0
        while steps * dt < max_time_s:
            lmp.command(f"run {chunk} post no")
            steps += chunk
            calm = calm + 1 if abs(float(lmp.extract_variable("vz"))) < 2e-3 and \
                steps * dt > 3e-3 else 0
            if calm >= 2:
                break
        x, r, kind = sphere_arrays(lmp)
        ball = kind == IMPACTOR
        bottom = float(x[ball, 2][0] - r[ball][0])
        depth = surface - bottom
        return {"ball_diameter_m": ball_diameter_m, "ball_density_kg_m3": ball_density_kg_m3,
                "drop_height_m": drop_height_m, "depth_m": depth,
                "total_drop_m": drop_height_m + depth, "at_rest": calm >= 2,
                "simulated_s": steps * dt}
    finally:
        lmp.close()


def repose_angle(material: Material, seed: int = 1, threads: int = 1) -> dict:
    """Angle of repose of the grains: a column (60 mm high, 30 mm wide, periodic
    20 mm deep) against a wall collapses onto a floor roughened by a fixed layer of
    grains; the slope of its settled free surface, fitted where it is straight (the
    middle of the heap), gives ``mu = tan(angle)``. A collapsed column settles a
    little below the angle of repose of a slowly built heap; said in the report."""
    d_max = material.grain_diameter_max_m
    spacing = 1.05 * d_max
    length, depth, height = 0.15, 0.02, 0.06
    top = height + 4 * d_max
    lmp = new_instance(None, threads)
    try:
        start_session(lmp)
        for line in ("boundary fm p fm",
                     f"region box block 0 {length} 0 {depth} 0 {top}", "create_box 2 box",
                     f"lattice sc {spacing:.8g}",
                     f"region floor block {0.5 * spacing} {length - 0.5 * spacing} 0 {depth} "
                     f"{0.5 * spacing} {1.1 * spacing} units box",
                     f"create_atoms {IMPACTOR} region floor",
                     f"region col block {0.5 * spacing} 0.03 0 {depth} {1.6 * spacing} {height} "
                     "units box",
                     f"create_atoms {GRAIN} region col"):
            lmp.command(line)
        lmp.command(f"variable dia atom {material.grain_diameter_min_m:.8g}+random(0,1,"
                    f"{seed * 7919 + 5})*{d_max - material.grain_diameter_min_m:.8g}")
        lmp.command("set group all diameter v_dia")
        lmp.command(f"set group all density {material.grain_density_kg_m3}")
        lmp.command(f"displace_atoms all random {0.05 * d_max} {0.05 * d_max} 0 {seed + 11} "
                    "units box")
        c = material.contact()
        lmp.command(f"neighbor {0.3 * d_max} bin")
        lmp.command("neigh_modify delay 0 every 1 check yes")
        for command in pair_commands(material, material.friction):
            lmp.command(command)
        lmp.command(f"timestep {c['time_step']:.8g}")
        contact = wall_model(material, material.friction)
        lmp.command(f"fix walls all wall/gran {contact} xplane 0.0 {length}")
        lmp.command(f"fix floorwall all wall/gran {contact} zplane 0.0 NULL")
        lmp.command(f"group moving type {GRAIN}")
        lmp.command(f"fix grav moving gravity {GRAVITY} vector 0 0 -1")
        lmp.command("fix integrate moving nve/sphere")
        lmp.command("thermo_style custom step atoms ke")
        mass = material.grain_density_kg_m3 * math.pi / 6 * material.grain_diameter_m**3
        threshold = 1e-6 * mass * GRAVITY * material.grain_diameter_m
        simulated = settle(lmp, material, 0.02, 2.0, threshold)
        x, r, kind = sphere_arrays(lmp)
        sel = kind == GRAIN
        x, r = x[sel], r[sel]
        bins = np.arange(0.0, length, 2 * material.grain_diameter_m)
        k = np.digitize(x[:, 0], bins)
        centres, heights = [], []
        for b in np.unique(k):
            m = k == b
            if m.sum() >= 3:
                centres.append(x[m, 0].mean())
                heights.append(np.max(x[m, 2] + r[m]))
        centres, heights = np.asarray(centres), np.asarray(heights)
        # the straight part: between 20 % and 80 % of the heap's height
        hmax = heights.max()
        mid = (heights > 0.2 * hmax) & (heights < 0.8 * hmax)
        slope = np.polyfit(centres[mid], heights[mid], 1)[0] if mid.sum() >= 3 else np.nan
        angle = math.degrees(math.atan(-slope))
        return {"method": "column collapse against a wall onto a rough floor, slope fitted "
                          "between 20 % and 80 % of the heap's height",
                "grains": int(sel.sum()), "angle_deg": angle,
                "mu": math.tan(math.radians(angle)), "simulated_s": simulated,
                "points_fitted": int(mid.sum())}
    finally:
        lmp.close()


def collide_pair(material: Material, speed: float, diameter: float | None = None) -> dict:
    """Two grains of ``diameter`` (default the smallest) meeting head-on at the relative
    speed ``speed``, alone and without gravity, integrated with the campaign's contact
    law and time step: the normal restitution (separating over approaching speed) and
    the contact's duration (from the first step with overlap to the last), against
    which a contact law is checked (``tests/test_dem_contacts.py``)."""
    d = material.grain_diameter_min_m if diameter is None else diameter
    dt = material.contact()["time_step"]
    lmp = new_instance(None)
    try:
        start_session(lmp)
        for command in ("boundary f f f", f"region box block {-4 * d} {4 * d} {-2 * d} "
                        f"{2 * d} {-2 * d} {2 * d} units box", "create_box 2 box",
                        f"create_atoms {GRAIN} single {-0.5 * d - 1e-6} 0 0 units box",
                        f"create_atoms {GRAIN} single {0.5 * d + 1e-6} 0 0 units box",
                        f"set group all diameter {d}",
                        f"set group all density {material.grain_density_kg_m3}",
                        f"neighbor {0.3 * d} bin", *pair_commands(material, material.friction),
                        f"timestep {dt:.10g}", "fix integrate all nve/sphere",
                        "group left id 1", "group right id 2",
                        f"velocity left set {0.5 * speed:.10g} 0 0 units box",
                        f"velocity right set {-0.5 * speed:.10g} 0 0 units box",
                        "variable gap equal x[2]-x[1]", "variable vrel equal vx[2]-vx[1]"):
            lmp.command(command)
        first = last = None
        parted = False
        for step in range(1, 200000):
            lmp.command("run 1 pre no post no")
            touching = float(lmp.extract_variable("gap")) < d
            if touching and first is None:
                first = step
            if touching:
                last = step
            elif first is not None:
                parted = True
                break
        separating = float(lmp.extract_variable("vrel"))
    finally:
        lmp.close()
    if first is None:
        raise RuntimeError("collide_pair: the grains never touched")
    if not parted:
        raise RuntimeError(f"collide_pair: the grains still touched after {step} steps")
    return {"restitution": separating / speed, "duration_s": (last - first + 1) * dt,
            "time_step_s": dt, "steps_in_contact": last - first + 1}


__all__ = ["collide_pair", "drop_ball", "repose_angle"]
