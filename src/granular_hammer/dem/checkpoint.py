"""Compact checkpoints of a series between blows: what resuming needs, small enough to
commit (issue 37.7).

A LAMMPS restart file holds every per-atom array and the contacts' tangential
history: about 4 MB (gzip) for the 18,000-grain tube, which is why the first
campaign's restarts made the history 500 MB. Between blows the bed and the impactor
are at rest, and a series resumes from

- the sphere centres (float64: a contact's overlap under the bed's weight is
  ~1e-8 m at the stiffest contacts studied, which float32 at 0.1 m would not keep),
- their diameters and masses (float64), types (grain or impactor shell, int8), and
- their velocities (float32: at rest they are below the rest speed).

Not kept: the tangential history of the contacts (LAMMPS does not expose it), the
angular velocities and the image flags. Resuming without the tangential history
lets contacts slip that were held by static friction; whether that moves the next
blow's rest depth is measured (``tests/test_dem.py`` on the smoke bed), not assumed:
the grains then move a median 0.1 um from where the restart's go, and the next rest
depths by as much as a displacement of every grain by 1e-12 m moves them (the
engine's rest depth is chaotic at the 0.1 mm level; see that test).

A checkpoint is ``blow_NNN.compact.npz`` (``numpy.savez_compressed``) beside the
series' ``state.json``: about 53 bytes per sphere, 1.1 MB for the tube.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

FORMAT = 1
SUFFIX = ".compact.npz"


def name(blows_done: int) -> str:
    """The checkpoint's file name after ``blows_done`` blows."""
    return f"blow_{blows_done:03d}{SUFFIX}"


def blow_of(path: Path) -> int:
    """The blow a checkpoint file was written after, from its name."""
    return int(path.name[5:8])


def save(lmp, path: Path) -> None:
    """Write the spheres of a LAMMPS instance (at rest between blows) to ``path``."""
    n = lmp.extract_setting("nlocal")
    ids = np.array(lmp.numpy.extract_atom("id"), copy=True)[:n]
    order = np.argsort(ids)
    arrays = {
        "format": np.array(FORMAT),
        "id": ids[order].astype(np.int32),
        "kind": np.array(lmp.numpy.extract_atom("type"), copy=True)[:n][order].astype(np.int8),
        "x": np.array(lmp.numpy.extract_atom("x"), copy=True)[:n][order].astype(np.float64),
        "v": np.array(lmp.numpy.extract_atom("v"), copy=True)[:n][order].astype(np.float32),
        "diameter": 2.0 * np.array(lmp.numpy.extract_atom("radius"), copy=True)[:n][order],
        "mass": np.array(lmp.numpy.extract_atom("rmass"), copy=True)[:n][order],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    scratch = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(scratch, **arrays)
    scratch.replace(path)


def load(path: Path) -> dict:
    """A checkpoint's arrays; a file of another format is refused."""
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    if int(arrays.get("format", -1)) != FORMAT:
        raise ValueError(f"{path}: not a compact checkpoint of format {FORMAT}")
    return arrays


def create(lmp, arrays: dict) -> None:
    """Put a checkpoint's spheres into a LAMMPS instance whose box exists (``create_box``
    done, ``atom_style sphere``), with their diameters, masses and velocities."""
    n = len(arrays["id"])
    lmp.create_atoms(n, arrays["id"].tolist(), arrays["kind"].astype(int).tolist(),
                     arrays["x"].ravel().tolist(), arrays["v"].astype(float).ravel().tolist())
    if lmp.get_natoms() != n:
        raise RuntimeError(f"compact checkpoint: {n} spheres given, {lmp.get_natoms()} "
                           "created (some lay outside the box)")
    local = lmp.extract_setting("nlocal")
    ids = np.array(lmp.numpy.extract_atom("id"), copy=True)[:local]
    where = np.searchsorted(arrays["id"], ids)
    radius = lmp.numpy.extract_atom("radius")
    radius[:local] = 0.5 * arrays["diameter"][where]
    lmp.numpy.extract_atom("rmass")[:local] = arrays["mass"][where]


__all__ = ["FORMAT", "SUFFIX", "blow_of", "create", "load", "name", "save"]
