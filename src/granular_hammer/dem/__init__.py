"""Virtual experiments: the paper's set-up simulated with a discrete-element engine
(LAMMPS, the optional ``dem`` extra), written as a data set in the project's format.

``granular-hammer dem SPEC --out DIR`` runs a campaign (:mod:`.spec` describes the
spec, :mod:`.engine` the simulation, :mod:`.campaign` the resumable runner and the
output folder). Nothing here imports JAX.
"""

from granular_hammer.dem.spec import Bed, Campaign, Material, Series, SpecError, load_campaign

__all__ = ["Bed", "Campaign", "Material", "Series", "SpecError", "load_campaign"]
