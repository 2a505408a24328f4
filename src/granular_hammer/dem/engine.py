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

The engine's code lives by concern: :mod:`~granular_hammer.dem.lammps` (the session,
contacts, walls, restarts), :mod:`~granular_hammer.dem.bed` (pouring, settling, the
surface and packing), :mod:`~granular_hammer.dem.series` (the impactor, opening a
series), :mod:`~granular_hammer.dem.blow` (one blow), :mod:`~granular_hammer.dem.checks`
(repose angle, ball drop); this module gathers their public names.
"""

from granular_hammer.dem.bed import (
    POUR_S,
    SETTLE_S,
    packing_fraction,
    packing_near_impactor,
    prepare_bed,
    surface_height,
)
from granular_hammer.dem.checks import drop_ball, repose_angle
from granular_hammer.dem.lammps import (
    GRAIN,
    GRAVITY,
    IMPACTOR,
    DemUnavailable,
    bed_centre,
    engine_version,
    load_lammps,
    read_bodies,
    sphere_arrays,
)
from granular_hammer.dem.series import (
    CONE_HALF_ANGLE,
    SeriesState,
    impactor_shell,
    open_compact,
    resume_series,
    start_series,
    tip_height,
)

__all__ = ["CONE_HALF_ANGLE", "GRAIN", "GRAVITY", "IMPACTOR", "POUR_S", "SETTLE_S",
           "DemUnavailable", "SeriesState", "bed_centre", "drop_ball", "engine_version",
           "impactor_shell", "load_lammps", "open_compact", "packing_fraction",
           "packing_near_impactor", "prepare_bed", "read_bodies", "repose_angle",
           "resume_series", "sphere_arrays", "start_series", "surface_height", "tip_height"]
