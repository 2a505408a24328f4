"""LAMMPS as the discrete-element engine: beds, the impactor, blows, restarts.

Why LAMMPS: it is an established, maintained engine installable from the registry
(``pip install "lammps[mpi]"``, the ``dem`` extra), with granular contact models and
walls (GRANULAR), rigid bodies (RIGID) and restart files; Debian's LIGGGHTS lacks
multisphere bodies and Yade is a far larger install. The engine is driven through
its Python interface, one process, one core by default.

Model: polydisperse spheres with linear spring-dashpot contacts and Coulomb friction
(``gran/hooke/history``), the same law against the floor and the container wall;
gravity on everything. The impactor is a hollow rigid shell of small spheres (a
cylinder ending in a 60-degree cone, as in the paper), constrained to move
vertically without rotating (the lab's guided impactor). A blow sets the velocity
of impactor plus hammer to ``v_i = sqrt(2 g h) m_i / m`` (the paper's perfectly
inelastic collision), with the total mass ``m = m_0 + m_i`` moving; the series
then waits for rest, lets the grains settle, records the depth and writes a
restart file.
"""

from __future__ import annotations

import ctypes
import math
import sys
import time
from pathlib import Path

import numpy as np

from granular_hammer.dem.blow import impact_velocity
from granular_hammer.dem.spec import Bed, Campaign, Material, Series

GRAVITY = 9.81
GRAIN, IMPACTOR = 1, 2
SHELL_FRACTION = 0.7
"""Shell spheres of the impactor, in mean grain diameters (closer than a grain fits)."""
SHELL_SPACING = 0.8
"""Distance between neighbouring shell spheres, in shell-sphere diameters."""
CONE_HALF_ANGLE = math.radians(30.0)  # the paper's 60-degree conical head


class DemUnavailable(RuntimeError):
    """The DEM engine is not installed or cannot be loaded."""


def load_lammps():
    """Import LAMMPS's Python module, loading the MPI library that the wheel's extra
    installs into the environment's ``lib/`` (not on the loader's path)."""
    for folder in {Path(sys.prefix) / "lib", Path(sys.base_prefix) / "lib"}:
        candidate = folder / "libmpi.so.12"
        if candidate.exists():
            ctypes.CDLL(str(candidate), mode=ctypes.RTLD_GLOBAL)
            break
    try:
        from lammps import lammps
    except ImportError as err:
        raise DemUnavailable(
            "the DEM engine is not installed: pip install 'granular-hammer[dem]' "
            f"(LAMMPS with its MPI library) ({err})") from None
    return lammps


def engine_version() -> str:
    lmp = _new(None)
    try:
        return f"LAMMPS {lmp.version()}"
    finally:
        lmp.close()


def _new(log: Path | None, threads: int = 1):
    lammps = load_lammps()
    args = ["-screen", "none", "-log", str(log) if log else "none", "-nocite"]
    if threads > 1:
        args += ["-suffix", "omp", "-package", "omp", str(threads)]
    try:
        return lammps(cmdargs=args)
    except OSError as err:
        raise DemUnavailable(f"LAMMPS could not be started: {err}") from None


def _contact_args(material: Material, friction: float) -> str:
    c = material.contact()
    return f"{c['k_n']:.8g} {c['k_t']:.8g} {c['gamma_n']:.8g} {c['gamma_t']:.8g} {friction:.6g} 1"


def _box(bed: Bed, material: Material, top: float) -> tuple[str, str]:
    """(boundary, region box) commands for the bed's shape."""
    if bed.shape == "periodic":
        return "boundary p p fm", f"region box block 0 {bed.width_m} 0 {bed.width_m} 0 {top}"
    r = 0.5 * bed.width_m
    pad = material.grain_diameter_max_m
    return "boundary f f fm", f"region box block {-r - pad} {r + pad} {-r - pad} {r + pad} 0 {top}"


def _walls(lmp, bed: Bed, material: Material, friction: float, top: float) -> None:
    contact = _contact_args(material, friction)
    lmp.command(f"fix floor all wall/gran hooke/history {contact} zplane 0.0 NULL")
    if bed.shape == "cylinder":
        lmp.command(f"region container cylinder z 0 0 {0.5 * bed.width_m} 0 {top} side in "
                    "units box")
        lmp.command(f"fix side all wall/gran/region hooke/history {contact} region container")


def _common(lmp, bed: Bed, material: Material, friction: float, top: float) -> None:
    c = material.contact()
    lmp.command(f"neighbor {0.3 * material.grain_diameter_max_m} bin")
    lmp.command("neigh_modify delay 0 every 1 check yes")
    lmp.command(f"pair_style gran/hooke/history {_contact_args(material, friction)}")
    lmp.command("pair_coeff * *")
    lmp.command(f"timestep {c['time_step']:.8g}")
    _walls(lmp, bed, material, friction, top)
    lmp.command(f"fix grav all gravity {GRAVITY} vector 0 0 -1")


def sphere_arrays(lmp):
    """Centres, radii and types of the spheres this process holds: ``(x, r, type)``."""
    x = np.array(lmp.numpy.extract_atom("x"), copy=True)
    r = np.array(lmp.numpy.extract_atom("radius"), copy=True)
    kind = np.array(lmp.numpy.extract_atom("type"), copy=True)
    n = lmp.extract_setting("nlocal")
    return x[:n], r[:n], kind[:n]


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


def _read_restart(restart: Path, log=None, threads: int = 1):
    """A LAMMPS instance holding a (gunzipped) restart file's atoms and box, with the
    settings every run here uses that a restart does not store."""
    lmp = _new(log, threads)
    lmp.command("units si")  # read_restart sets the rest
    lmp.command(f"read_restart {restart}")
    lmp.command("newton off")
    lmp.command("comm_modify vel yes")
    return lmp


def read_bodies(restart: Path):
    """Positions, radii and types of every sphere in a (gunzipped) restart file: the
    grains (type 1) and the impactor's shell (type 2)."""
    lmp = _read_restart(restart)
    try:
        return sphere_arrays(lmp)
    finally:
        lmp.close()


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
    cx, cy = bed_centre(bed)
    dx, dy = x[:, 0] - cx, x[:, 1] - cy
    if bed.shape == "periodic":
        w = bed.width_m
        dx, dy = (dx + w / 2) % w - w / 2, (dy + w / 2) % w - w / 2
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


def _kinetic_energy_per_grain(lmp) -> float:
    return float(lmp.get_thermo("ke")) / max(1, lmp.get_natoms())


def _settle(lmp, material: Material, chunk_s: float, max_s: float, threshold: float,
            elapsed: float = 0.0, after_chunk=None) -> float:
    """Run until the mean kinetic energy per atom is below ``threshold`` [J], or for
    ``max_s`` of simulated time counted from ``elapsed`` (a resumed run's time so far).
    ``after_chunk(elapsed)`` is called after each chunk that did not settle."""
    dt = material.contact()["time_step"]
    steps = max(1, int(chunk_s / dt))
    while elapsed < max_s:
        lmp.command(f"run {steps}")
        elapsed += steps * dt
        if _kinetic_energy_per_grain(lmp) < threshold:
            break
        if after_chunk is not None:
            after_chunk(elapsed)
    return elapsed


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
        lmp, progress["box_top_m"] = _pour_start(material, bed, mean_volume, log, threads)
    else:
        raw, progress = resume[0], dict(resume[1])
        lmp = _read_restart(raw, log, threads)
        friction = (material.preparation_friction if progress["phase"] == "pour"
                    else material.friction)
        _common(lmp, bed, material, friction, progress["box_top_m"])
        _integrate_all(lmp)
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
            progress["poured_s"] = _settle(lmp, material, 0.02, POUR_S, threshold,
                                           progress["poured_s"], after_chunk)
            # The working friction, then settle again under it.
            lmp.command(f"pair_style gran/hooke/history "
                        f"{_contact_args(material, material.friction)}")
            lmp.command("pair_coeff * *")
            lmp.command("unfix floor")
            if bed.shape == "cylinder":
                lmp.command("unfix side")
                lmp.command("region container delete")
            _walls(lmp, bed, material, material.friction, top)
            progress["phase"] = "settle"
        progress["settled_s"] = _settle(lmp, material, 0.01, SETTLE_S, threshold,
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


def _integrate_all(lmp) -> None:
    lmp.command("fix integrate all nve/sphere")
    lmp.command("compute_modify thermo_temp dynamic/dof yes")
    lmp.command("thermo_style custom step atoms ke")
    lmp.command("thermo 5000")


def _pour_start(material: Material, bed: Bed, mean_volume: float, log, threads):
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
    lmp = _new(log, threads)
    try:
        lmp.command("units si")
        lmp.command("atom_style sphere")
        lmp.command("atom_modify map array")
        lmp.command("newton off")
        lmp.command("comm_modify vel yes")
        boundary, box = _box(bed, material, top)
        lmp.command(boundary)
        lmp.command(box)
        lmp.command("create_box 2 box")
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
        _common(lmp, bed, material, material.preparation_friction, top)
        _integrate_all(lmp)
    except BaseException:
        lmp.close()
        raise
    return lmp, top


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


def bed_centre(bed: Bed) -> tuple[float, float]:
    """The lateral position of the impactor's axis: the box's middle."""
    return (0.5 * bed.width_m, 0.5 * bed.width_m) if bed.shape == "periodic" else (0.0, 0.0)


def _open_restart(restart: Path, bed: Bed, material: Material, top: float, log, threads):
    lmp = _read_restart(restart, log, threads)
    _series_setup(lmp, bed, material, top)
    return lmp


def _series_setup(lmp, bed: Bed, material: Material, top: float) -> None:
    """Contacts, walls, gravity, groups and the impactor's variables of a series."""
    _common(lmp, bed, material, material.friction, top)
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


def start_series(campaign: Campaign, series: Series, bed_restart: Path, bed_info: dict,
                 log: Path | None = None, threads: int = 1):
    """Open the bed, put the impactor in with its tip ``initial_depth_m`` below the
    measured free surface (grains in its way removed), let the grains settle around
    the held impactor, and return ``(lmp, state)`` ready for the first blow."""
    material, bed = campaign.material, campaign.beds[series.bed]
    top = bed_info["box_top_m"]
    lmp = _open_restart(bed_restart, bed, material, top, log, threads)
    surface = bed_info["surface_m"]
    tip = surface - series.initial_depth_m
    length = surface - tip + 0.5 * (top - surface)
    points, diameter = impactor_shell(series, material, tip, length)
    cx, cy = bed_centre(bed)
    points[:, 0] += cx
    points[:, 1] += cy
    before = lmp.get_natoms()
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
    # The grains settle around the held impactor (not integrated: it does not move).
    _settle(lmp, material, 0.005, 0.05, 1e-5 * material.grain_density_kg_m3 * math.pi / 6
            * material.grain_diameter_m**3 * GRAVITY * material.grain_diameter_m)
    xcm = float(lmp.extract_variable("zc"))
    state = SeriesState(
        series=series.id, bed=series.bed, blows_done=0, depths_m=[], blow_seconds=[],
        wall_clock_s=[], steps=[], status="running", surface_m=surface, tip0_z_m=tip,
        xcm0_z_m=xcm, grains_removed=int(removed), impactor_spheres=n,
        impactor_sphere_diameter_m=diameter, impactor_length_m=length,
        impact_velocity_m_s=impact_velocity(series), box_top_m=top)
    return lmp, state


def resume_series(campaign: Campaign, series: Series, restart: Path, state: SeriesState,
                  log: Path | None = None, threads: int = 1):
    """Open a series' restart file written after its last blow."""
    bed = campaign.beds[series.bed]
    return _open_restart(restart, bed, campaign.material, state["box_top_m"], log, threads)


def open_compact(campaign: Campaign, series: Series, path: Path, state: SeriesState,
                 log: Path | None = None, threads: int = 1):
    """Open a series from a compact checkpoint (:mod:`granular_hammer.dem.checkpoint`)
    written after a blow: the box, the spheres with their masses, and the series'
    settings, as :func:`resume_series` opens a restart file."""
    from granular_hammer.dem import checkpoint

    material, bed = campaign.material, campaign.beds[series.bed]
    arrays = checkpoint.load(path)
    lmp = _new(log, threads)
    try:
        lmp.command("units si")
        lmp.command("atom_style sphere")
        lmp.command("atom_modify map array")
        lmp.command("newton off")
        lmp.command("comm_modify vel yes")
        boundary, box = _box(bed, material, state["box_top_m"])
        lmp.command(boundary)
        lmp.command(box)
        lmp.command("create_box 2 box")
        checkpoint.create(lmp, arrays)
        _series_setup(lmp, bed, material, state["box_top_m"])
    except BaseException:
        lmp.close()
        raise
    return lmp


def tip_height(state: SeriesState) -> float:
    """Height of the tip above the floor after the last blow."""
    depth = state["depths_m"][-1] if state["depths_m"] else state["surface_m"] - state[
        "tip0_z_m"]
    return state["surface_m"] - depth


def drop_ball(material: Material, bed: Bed, bed_restart: Path, bed_info: dict,
              ball_diameter_m: float, ball_density_kg_m3: float, drop_height_m: float,
              threads: int = 1, max_time_s: float = 0.5) -> dict:
    """A single sphere dropped from ``drop_height_m`` (its bottom above the free
    surface) into the bed; returns its penetration depth (bottom below the free
    surface at rest) and the total drop ``H = h + depth`` (Uehara et al. 2003)."""
    top = bed_info["box_top_m"]
    lmp = _open_restart(bed_restart, bed, material, top, None, threads)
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
    lmp = _new(None, threads)
    try:
        for line in ("units si", "atom_style sphere", "atom_modify map array", "newton off",
                     "comm_modify vel yes", "boundary fm p fm",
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
        lmp.command(f"pair_style gran/hooke/history {_contact_args(material, material.friction)}")
        lmp.command("pair_coeff * *")
        lmp.command(f"timestep {c['time_step']:.8g}")
        contact = _contact_args(material, material.friction)
        lmp.command(f"fix walls all wall/gran hooke/history {contact} xplane 0.0 {length}")
        lmp.command(f"fix floorwall all wall/gran hooke/history {contact} zplane 0.0 NULL")
        lmp.command(f"group moving type {GRAIN}")
        lmp.command(f"fix grav moving gravity {GRAVITY} vector 0 0 -1")
        lmp.command("fix integrate moving nve/sphere")
        lmp.command("thermo_style custom step atoms ke")
        mass = material.grain_density_kg_m3 * math.pi / 6 * material.grain_diameter_m**3
        threshold = 1e-6 * mass * GRAVITY * material.grain_diameter_m
        simulated = _settle(lmp, material, 0.02, 2.0, threshold)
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


__all__ = ["DemUnavailable", "open_compact", "POUR_S", "SETTLE_S", "SeriesState",
           "drop_ball", "engine_version", "impactor_shell", "load_lammps",
           "packing_fraction", "packing_near_impactor", "prepare_bed", "read_bodies",
           "repose_angle", "resume_series", "start_series", "surface_height", "tip_height"]
