"""The LAMMPS session every DEM run uses: loading the engine and its MPI library, the
contact law, the box and walls, restart files, and the spheres' arrays.
"""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np

from granular_hammer.dem.spec import Bed, Material

GRAVITY = 9.81
GRAIN, IMPACTOR = 1, 2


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
    lmp = new_instance(None)
    try:
        return f"LAMMPS {lmp.version()}"
    finally:
        lmp.close()


def new_instance(log: Path | None, threads: int = 1):
    lammps = load_lammps()
    args = ["-screen", "none", "-log", str(log) if log else "none", "-nocite"]
    if threads > 1:
        args += ["-suffix", "omp", "-package", "omp", str(threads)]
    try:
        return lammps(cmdargs=args)
    except OSError as err:
        raise DemUnavailable(f"LAMMPS could not be started: {err}") from None


def _gran_args(c: dict, friction: float) -> str:
    """``Kn Kt gamma_n gamma_t xmu dampflag`` of LAMMPS's ``gran/*/history`` styles."""
    return f"{c['k_n']:.8g} {c['k_t']:.8g} {c['gamma_n']:.8g} {c['gamma_t']:.8g} {friction:.6g} 1"


def contact_args(material: Material, friction: float) -> str:
    """The arguments of ``gran/hooke/history`` (Hooke contacts)."""
    return _gran_args(material.contact(), friction)


def granular_model(material: Material, friction: float) -> str:
    """The contact model of LAMMPS's ``granular`` styles for Hertz contacts:
    Hertz with the grains' modulus and Poisson ratio, the normal restitution at every
    speed (``damping coeff_restitution``), Mindlin friction (its stiffness from the
    modulus, ``NULL``; tangential damping as the normal, 1.0)."""
    return (f"hertz/material {material.young_modulus_pa:.8g} {material.restitution:.6g} "
            f"{material.poisson_ratio:.6g} tangential mindlin NULL 1.0 {friction:.6g} "
            "damping coeff_restitution")


def viscoelastic_args(material: Material, friction: float) -> str:
    """The arguments of ``gran/hertz/history`` (``hertz_viscoelastic`` contacts:
    :meth:`~granular_hammer.dem.spec.Material.viscoelastic_constants`)."""
    return _gran_args(material.viscoelastic_constants(), friction)


def pair_commands(material: Material, friction: float) -> tuple[str, str]:
    """The ``pair_style`` and ``pair_coeff`` commands of the material's contact law."""
    if material.contact_law == "hertz":
        return "pair_style granular", f"pair_coeff * * {granular_model(material, friction)}"
    if material.contact_law == "hertz_viscoelastic":
        return (f"pair_style gran/hertz/history {viscoelastic_args(material, friction)}",
                "pair_coeff * *")
    return f"pair_style gran/hooke/history {contact_args(material, friction)}", "pair_coeff * *"


def wall_model(material: Material, friction: float) -> str:
    """The contact law of a ``fix wall/gran`` (the same as between grains; against a
    wall ``R*`` is the grain's radius and ``m*`` its mass)."""
    if material.contact_law == "hertz":
        return f"granular {granular_model(material, friction)}"
    if material.contact_law == "hertz_viscoelastic":
        return f"hertz/history {viscoelastic_args(material, friction)}"
    return f"hooke/history {contact_args(material, friction)}"


def box_commands(bed: Bed, material: Material, top: float) -> tuple[str, str]:
    """(boundary, region box) commands for the bed's shape."""
    if bed.shape == "periodic":
        return "boundary p p fm", f"region box block 0 {bed.width_m} 0 {bed.width_m} 0 {top}"
    r = 0.5 * bed.width_m
    pad = material.grain_diameter_max_m
    return "boundary f f fm", f"region box block {-r - pad} {r + pad} {-r - pad} {r + pad} 0 {top}"


def create_bed_box(lmp, bed: Bed, material: Material, top: float) -> None:
    """Open a session on ``lmp`` (:func:`start_session`) and create the bed's box, empty,
    with room for the two sphere types (grains, the impactor's shell)."""
    start_session(lmp)
    for command in box_commands(bed, material, top):
        lmp.command(command)
    lmp.command("create_box 2 box")


def walls(lmp, bed: Bed, material: Material, friction: float, top: float) -> None:
    contact = wall_model(material, friction)
    lmp.command(f"fix floor all wall/gran {contact} zplane 0.0 NULL")
    if bed.shape == "cylinder":
        lmp.command(f"region container cylinder z 0 0 {0.5 * bed.width_m} 0 {top} side in "
                    "units box")
        lmp.command(f"fix side all wall/gran/region {contact} region container")


def common_setup(lmp, bed: Bed, material: Material, friction: float, top: float) -> None:
    c = material.contact()
    lmp.command(f"neighbor {0.3 * material.grain_diameter_max_m} bin")
    lmp.command("neigh_modify delay 0 every 1 check yes")
    for command in pair_commands(material, friction):
        lmp.command(command)
    lmp.command(f"timestep {c['time_step']:.8g}")
    walls(lmp, bed, material, friction, top)
    lmp.command(f"fix grav all gravity {GRAVITY} vector 0 0 -1")


def bed_centre(bed: Bed) -> tuple[float, float]:
    """The lateral position of the impactor's axis: the box's middle."""
    return (0.5 * bed.width_m, 0.5 * bed.width_m) if bed.shape == "periodic" else (0.0, 0.0)


def axis_offsets(x, bed: Bed):
    """Lateral offsets ``(dx, dy)`` of the centres ``x`` from the impactor's axis, the
    nearest periodic image in a periodic bed."""
    cx, cy = bed_centre(bed)
    dx, dy = x[:, 0] - cx, x[:, 1] - cy
    if bed.shape == "periodic":
        w = bed.width_m
        dx, dy = (dx + w / 2) % w - w / 2, (dy + w / 2) % w - w / 2
    return dx, dy


def start_session(lmp) -> None:
    """The commands every session of the package opens with: SI units, finite-size
    spheres addressed by id, no Newton's third law across processes, velocities
    communicated (granular contacts need them)."""
    for command in ("units si", "atom_style sphere", "atom_modify map array", "newton off",
                    "comm_modify vel yes"):
        lmp.command(command)


def sphere_arrays(lmp):
    """Centres, radii and types of the spheres this process holds: ``(x, r, type)``."""
    x = np.array(lmp.numpy.extract_atom("x"), copy=True)
    r = np.array(lmp.numpy.extract_atom("radius"), copy=True)
    kind = np.array(lmp.numpy.extract_atom("type"), copy=True)
    n = lmp.extract_setting("nlocal")
    return x[:n], r[:n], kind[:n]


def read_restart(restart: Path, log=None, threads: int = 1):
    """A LAMMPS instance holding a (gunzipped) restart file's atoms and box, with the
    settings every run here uses that a restart does not store."""
    lmp = new_instance(log, threads)
    lmp.command("units si")  # read_restart sets the rest
    lmp.command(f"read_restart {restart}")
    lmp.command("newton off")
    lmp.command("comm_modify vel yes")
    return lmp


def read_bodies(restart: Path):
    """Positions, radii and types of every sphere in a (gunzipped) restart file: the
    grains (type 1) and the impactor's shell (type 2)."""
    lmp = read_restart(restart)
    try:
        return sphere_arrays(lmp)
    finally:
        lmp.close()


def kinetic_energy_per_grain(lmp) -> float:
    return float(lmp.get_thermo("ke")) / max(1, lmp.get_natoms())


def settle(lmp, material: Material, chunk_s: float, max_s: float, threshold: float,
            elapsed: float = 0.0, after_chunk=None) -> float:
    """Run until the mean kinetic energy per atom is below ``threshold`` [J], or for
    ``max_s`` of simulated time counted from ``elapsed`` (a resumed run's time so far).
    ``after_chunk(elapsed)`` is called after each chunk that did not settle."""
    dt = material.contact()["time_step"]
    steps = max(1, int(chunk_s / dt))
    while elapsed < max_s:
        lmp.command(f"run {steps}")
        elapsed += steps * dt
        if kinetic_energy_per_grain(lmp) < threshold:
            break
        if after_chunk is not None:
            after_chunk(elapsed)
    return elapsed


__all__ = ["GRAIN", "GRAVITY", "IMPACTOR", "DemUnavailable", "axis_offsets", "bed_centre",
           "box_commands", "common_setup", "contact_args", "create_bed_box", "engine_version",
           "granular_model", "kinetic_energy_per_grain", "load_lammps", "new_instance",
           "pair_commands", "read_bodies", "read_restart", "settle", "sphere_arrays",
           "start_session", "walls", "wall_model"]
