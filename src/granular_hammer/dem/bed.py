"""A bed of grains: poured and settled (resumable), its free surface and packing,
and the packing around an impactor.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from granular_hammer.dem import checkpoint as compacts
from granular_hammer.dem.lammps import (
    GRAIN,
    GRAVITY,
    axis_offsets,
    common_setup,
    create_bed_box,
    new_instance,
    pair_commands,
    read_restart,
    settle,
    sphere_arrays,
    walls,
)
from granular_hammer.dem.spec import Bed, Material


def surface_height(lmp, bed: Bed, material: Material) -> float:
    """The free surface: over lateral cells of two grain diameters, the top of the
    highest grain, then the median over the cells (cells cut by the wall left out)."""
    x, r, kind = sphere_arrays(lmp)
    sel = kind == GRAIN
    x, r = x[sel], r[sel]
    cell = 2.0 * material.grain_diameter_m
    if bed.shape == "periodic":
        inside = np.ones(len(x), bool)
    else:
        inside = np.hypot(x[:, 0], x[:, 1]) < 0.5 * bed.width_m - cell
    ij = np.floor(x[inside, :2] / cell).astype(int)
    top = x[inside, 2] + r[inside]
    keys = ij[:, 0] * 100003 + ij[:, 1]
    order = np.argsort(keys)
    keys, top = keys[order], top[order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    highest = np.maximum.reduceat(top, starts)
    return float(np.median(highest))


def packing_fraction(lmp, bed: Bed, surface: float) -> float:
    """Solid fraction of the grains whose centres lie between 20 % and 80 % of the
    bed's height (away from the floor's and the surface's layering)."""
    x, r, kind = sphere_arrays(lmp)
    lo, hi = 0.2 * surface, 0.8 * surface
    sel = (kind == GRAIN) & (x[:, 2] > lo) & (x[:, 2] < hi)
    area = bed.width_m**2 if bed.shape == "periodic" else math.pi / 4 * bed.width_m**2
    return float(np.sum(4.0 / 3.0 * math.pi * r[sel] ** 3) / (area * (hi - lo)))


def packing_near_impactor(x, r, kind, bed: Bed, surface: float, tip_depth: float,
                          diameter: float) -> dict[str, float]:
    """Solid fraction of the grains in four regions around the impactor's axis (the
    bed's centre; lateral distances by the minimum image in a periodic box), from the
    volumes of the grains whose centres lie in each region. Depths below ``surface``;
    ``tip_depth`` and ``diameter`` d of the impactor [m]:

    - ``under``: within d of the axis, from the tip to d below it;
    - ``under_deeper``: the same, from d to 2 d below the tip;
    - ``beside``: d/2 + d_g to d + d_g from the axis (the grains along the shaft, a
      grain clear of its shell), from 0.3 of the tip's depth to 5 mm above the tip;
    - ``far``: 1.5 d to 1.95 d from the axis (within half a 4 d period), at the
      depths of ``under``.

    Given a pristine bed's spheres and the same tip depth, the same regions give the
    packing the impactor found there; the difference is what the blows did. In a
    cylinder a region is cut at the wall, and is NaN where nothing of it is inside
    (``far`` in a narrow tube)."""
    grain = kind == GRAIN
    x, r = x[grain], r[grain]
    dx, dy = axis_offsets(x, bed)
    rho, depth = np.hypot(dx, dy), surface - x[:, 2]
    volume = 4.0 / 3.0 * math.pi * r**3
    d_g = 2.0 * float(np.mean(r))

    wall = math.inf if bed.shape == "periodic" else 0.5 * bed.width_m

    def fraction(r_lo, r_hi, z_lo, z_hi):
        r_hi = min(r_hi, wall)  # in a cylinder, the part of the region inside it
        if r_lo >= r_hi or z_lo >= z_hi:
            return math.nan
        sel = (rho >= r_lo) & (rho < r_hi) & (depth >= z_lo) & (depth < z_hi)
        return float(volume[sel].sum() / (math.pi * (r_hi**2 - r_lo**2) * (z_hi - z_lo)))

    d, tip = diameter, tip_depth
    return {"under": fraction(0.0, d, tip, tip + d),
            "under_deeper": fraction(0.0, d, tip + d, tip + 2 * d),
            "beside": fraction(0.5 * d + d_g, d + d_g, 0.3 * tip, tip - 5e-3),
            "far": fraction(1.5 * d, 1.95 * d, tip, tip + d)}


POUR_S, SETTLE_S = 1.5, 0.3
"""Most simulated time for the pour (preparation friction) and the settling after it."""


def prepare_bed(material: Material, bed: Bed, restart: Path, log: Path | None = None,
                threads: int = 1, checkpoint=None, checkpoint_every_s: float = 600.0,
                resume: tuple[Path, dict] | None = None) -> dict:
    """Pour and settle a bed, switch to the working friction, measure it, and write
    ``restart``. Returns its provenance (grains, surface, packing fraction, times).

    A pour takes most of an hour for a 64 mm bed, so it can be stopped and resumed:
    every ``checkpoint_every_s`` seconds of wall clock (at the end of a chunk that
    did not settle) ``checkpoint(lmp, progress)`` is called to save the run (the
    caller writes the restart); ``resume = (restart_file, progress)`` goes on from
    such a save. ``progress`` holds the phase ("pour" or "settle"), the simulated
    time of the pour and of the settling so far, the box height and the wall clock
    spent so far."""
    started = time.perf_counter()
    c = material.contact()
    mean_volume = math.pi / 6 * np.mean(np.linspace(material.grain_diameter_min_m,
                                                    material.grain_diameter_max_m, 101) ** 3)
    # Grain potential energy scale m g d: settled when KE is 1e-5 of it per grain.
    mass = material.grain_density_kg_m3 * mean_volume
    threshold = 1e-5 * mass * GRAVITY * material.grain_diameter_m
    if resume is None:
        progress = {"phase": "pour", "poured_s": 0.0, "settled_s": 0.0, "wall_clock_s": 0.0}
        lmp, progress["box_top_m"] = pour_start(material, bed, mean_volume, log, threads)
    else:
        raw, progress = resume[0], dict(resume[1])
        lmp = (open_compact_bed(raw, bed, material, progress["box_top_m"], log, threads)
               if raw.name.endswith(compacts.SUFFIX) else read_restart(raw, log, threads))
        friction = (material.preparation_friction if progress["phase"] == "pour"
                    else material.friction)
        common_setup(lmp, bed, material, friction, progress["box_top_m"])
        integrate_all(lmp)
    top = progress["box_top_m"]
    spent_before = progress["wall_clock_s"]
    last_save = time.perf_counter()

    def after_chunk(elapsed: float) -> None:
        nonlocal last_save
        if checkpoint is None or time.perf_counter() - last_save < checkpoint_every_s:
            return
        progress["poured_s" if progress["phase"] == "pour" else "settled_s"] = elapsed
        progress["wall_clock_s"] = spent_before + time.perf_counter() - started
        checkpoint(lmp, dict(progress))
        last_save = time.perf_counter()

    try:
        if progress["phase"] == "pour":
            progress["poured_s"] = settle(lmp, material, 0.02, POUR_S, threshold,
                                           progress["poured_s"], after_chunk)
            # The working friction, then settle again under it.
            for command in pair_commands(material, material.friction):
                lmp.command(command)
            lmp.command("unfix floor")
            if bed.shape == "cylinder":
                lmp.command("unfix side")
                lmp.command("region container delete")
            walls(lmp, bed, material, material.friction, top)
            progress["phase"] = "settle"
        progress["settled_s"] = settle(lmp, material, 0.01, SETTLE_S, threshold,
                                        progress["settled_s"], after_chunk)
        surface = surface_height(lmp, bed, material)
        phi = packing_fraction(lmp, bed, surface)
        restart.parent.mkdir(parents=True, exist_ok=True)
        lmp.command(f"write_restart {restart}")
        info = {"bed": bed.name, "grains": int(lmp.get_natoms()), "surface_m": surface,
                "packing_fraction": phi,
                "simulated_s": progress["poured_s"] + progress["settled_s"],
                "wall_clock_s": spent_before + time.perf_counter() - started,
                "box_top_m": top, "time_step_s": c["time_step"], "seed": bed.seed}
        if "resettled_from" in progress:
            info["resettled_from"] = progress["resettled_from"]
        elif resume is not None:
            info["resumed_pour"] = True
        return info
    finally:
        lmp.close()


def open_compact_bed(path: Path, bed: Bed, material: Material, top: float, log=None,
                     threads: int = 1):
    """A LAMMPS instance holding a compact save of a pour
    (:mod:`granular_hammer.dem.checkpoint`): its box and spheres with their masses and
    velocities (not their spins, nor the contacts' tangential history), ready for
    :func:`common_setup` as a restart is."""
    arrays = compacts.load(path)
    lmp = new_instance(log, threads)
    try:
        create_bed_box(lmp, bed, material, top)
        compacts.create(lmp, arrays)
    except BaseException:
        lmp.close()
        raise
    return lmp


def integrate_all(lmp) -> None:
    lmp.command("fix integrate all nve/sphere")
    lmp.command("compute_modify thermo_temp dynamic/dof yes")
    lmp.command("thermo_style custom step atoms ke")
    lmp.command("thermo 5000")


def pour_start(material: Material, bed: Bed, mean_volume: float, log, threads):
    """A LAMMPS instance with the bed's grains on a loose lattice above the floor,
    ready to fall under the preparation friction; and the box's height."""
    d_max = material.grain_diameter_max_m
    spacing = 1.05 * d_max
    if bed.shape == "periodic":
        per_layer = int(bed.width_m / spacing) ** 2
        lateral = f"0 {bed.width_m} 0 {bed.width_m}"
    else:
        usable = 0.5 * bed.width_m - d_max
        per_layer = int(math.pi * (usable / spacing) ** 2)
        lateral = None
    area = bed.width_m**2 if bed.shape == "periodic" else math.pi / 4 * bed.width_m**2
    n_grains = int(0.61 * area * bed.height_m / mean_volume)
    layers = math.ceil(n_grains / max(1, per_layer))
    fill_top = d_max + layers * spacing
    top = fill_top + 2 * d_max
    lmp = new_instance(log, threads)
    try:
        create_bed_box(lmp, bed, material, top)
        lmp.command(f"lattice sc {spacing:.8g}")
        if lateral is not None:
            lmp.command(f"region fill block {lateral} {d_max} {fill_top} units box")
        else:
            lmp.command(f"region fill cylinder z 0 0 {0.5 * bed.width_m - d_max} {d_max} "
                        f"{fill_top} units box")
        lmp.command(f"create_atoms {GRAIN} region fill")
        lmp.command(f"variable dia atom {material.grain_diameter_min_m:.8g}+random(0,1,"
                    f"{bed.seed * 7919 + 1})*{d_max - material.grain_diameter_min_m:.8g}")
        lmp.command(f"set type {GRAIN} diameter v_dia")
        lmp.command(f"set type {GRAIN} density {material.grain_density_kg_m3}")
        lmp.command(f"displace_atoms all random {0.05 * d_max} {0.05 * d_max} 0 "
                    f"{bed.seed * 104729 + 3} units box")
        common_setup(lmp, bed, material, material.preparation_friction, top)
        integrate_all(lmp)
    except BaseException:
        lmp.close()
        raise
    return lmp, top


__all__ = ["POUR_S", "SETTLE_S", "integrate_all", "open_compact_bed", "packing_fraction",
           "packing_near_impactor", "pour_start", "prepare_bed", "surface_height"]
