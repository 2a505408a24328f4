"""The specification of a virtual-experiment campaign (a TOML file), validated.

A spec names the grains and their contacts (``[material]``), the beds to prepare
(``[[bed]]``: a laterally periodic box standing for an unbounded bed, or a cylinder
container, each poured with its own seed) and the series of blows to run
(``[[series]]``: an impactor, a hammer, a drop height, a starting depth, a number of
blows, and the bed it goes into). ``data/dem/spec.toml`` is the committed campaign.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path


class SpecError(ValueError):
    """A campaign spec that cannot be run; the message names the file and the entry."""


CONTACT_LAWS = ("hooke", "hertz", "hertz_viscoelastic")
"""``hooke``: a linear spring-dashpot of stiffness ``normal_stiffness_n_m`` (LAMMPS
``gran/hooke/history``); ``hertz``: Hertz-Mindlin contacts of grains of Young's modulus
``young_modulus_pa`` and Poisson ratio ``poisson_ratio`` (LAMMPS ``granular``,
``hertz/material`` with ``tangential mindlin`` and ``damping coeff_restitution``: the
normal restitution is ``restitution`` at every speed); ``hertz_viscoelastic``: the same
Hertz force and Mindlin's tangential stiffness (``k_n = 4/3 E*``, ``k_t = 8 G*``, both
times ``sqrt(R* delta)``) with a normal damping that grows as ``sqrt(delta)`` too
(LAMMPS ``gran/hertz/history``: the viscoelastic sphere's law, whose restitution falls
slowly with the speed, as ``1 - e`` in ``v^(1/5)``), ``restitution`` being that of two
mean grains meeting at ``hertz_reference_speed_m_s``. The second costs 1.75-1.95 times
fewer seconds a step than the first on the stiffness study's tube
(``benchmarks/dem_step_cost.py``): the ``granular`` style's generality, not Hertz's
law, is what costs."""

HERTZ_LAWS = ("hertz", "hertz_viscoelastic")
"""The contact laws set by the grains' modulus (no stiffness of their own)."""

HERTZ_KEYS = ("contact_law", "young_modulus_pa", "poisson_ratio", "hertz_reference_speed_m_s")
"""The keys that only Hertz contacts use: a Hooke material's settings leave them out,
as every state recorded before they existed does."""


@dataclass(frozen=True)
class Material:
    """Grains and contacts (Hooke or Hertz, with Coulomb friction: :data:`CONTACT_LAWS`)."""

    grain_diameter_min_m: float = 1.8e-3
    grain_diameter_max_m: float = 2.2e-3
    grain_density_kg_m3: float = 2500.0
    normal_stiffness_n_m: float = 4000.0
    restitution: float = 0.5
    friction: float = 0.5  # grain-grain, grain-impactor and grain-wall
    preparation_friction: float = 0.1  # while pouring: a denser bed, as tapping gives
    time_step_fraction: float = 1.0 / 15.0  # time step = this x the contact duration
    contact_law: str = "hooke"
    young_modulus_pa: float = 63e9  # Hertz only (soda-lime glass)
    poisson_ratio: float = 0.23  # Hertz only
    hertz_reference_speed_m_s: float = 1.0
    """Hertz only: the collision speed whose contact duration sets the time step (the
    duration shrinks as speed^-1/5; a blow's impact speed, sqrt(2 g h) m_h / (m_0 +
    m_h), stays below 1 m/s up to drops of 11 cm with a hammer twice the impactor's
    mass); for ``hertz_viscoelastic`` also the speed at which two mean grains part
    with ``restitution``."""

    @property
    def grain_diameter_m(self) -> float:
        return 0.5 * (self.grain_diameter_min_m + self.grain_diameter_max_m)

    def hertz_duration(self, diameter: float, speed: float) -> float:
        """The duration of an elastic Hertz collision of two grains of ``diameter``
        meeting at ``speed``: ``2.87 (m*^2 / (R* E*^2 v))^(1/5)`` with ``m* = m / 2``,
        ``R* = d / 4`` and ``E* = E / (2 (1 - nu^2))`` (Johnson, Contact Mechanics)."""
        mass = self.grain_density_kg_m3 * math.pi / 6.0 * diameter**3
        e_star = self.young_modulus_pa / (2.0 * (1.0 - self.poisson_ratio**2))
        return 2.87 * ((0.5 * mass) ** 2 / (0.25 * diameter * e_star**2 * speed)) ** 0.2

    def viscoelastic_constants(self) -> dict:
        """``k_n``, ``k_t``, ``gamma_n``, ``gamma_t`` of LAMMPS's ``gran/hertz/history``
        for ``hertz_viscoelastic``, whose normal force on an overlap ``delta`` is
        ``(k_n delta - m* gamma_n v_n) sqrt(R* delta)``: ``k_n = 4/3 E*`` (Hertz, ``E* = E
        / (2 (1 - nu^2))``), ``k_t = 8 G*`` (Mindlin, ``G* = G / (2 (2 - nu))``), and
        ``gamma_n`` such that two mean grains meeting at the reference speed part with
        ``restitution`` (:func:`viscoelastic_damping`); ``gamma_t = gamma_n``, as the
        ``hertz`` law damps the tangential motion like the normal one."""
        nu = self.poisson_ratio
        e_star = self.young_modulus_pa / (2.0 * (1.0 - nu**2))
        g_star = self.young_modulus_pa / (2.0 * (1.0 + nu)) / (2.0 * (2.0 - nu))
        k_n = 4.0 / 3.0 * e_star
        d = self.grain_diameter_m
        m_star = 0.5 * self.grain_density_kg_m3 * math.pi / 6.0 * d**3
        r_star = 0.25 * d
        v = self.hertz_reference_speed_m_s
        t0 = (m_star / (k_n * math.sqrt(r_star))) ** 0.4 * v**-0.2  # the collision's time
        gamma_n = viscoelastic_damping(self.restitution) / (math.sqrt(r_star * v) * t0**1.5)
        return {"k_n": k_n, "k_t": 8.0 * g_star, "gamma_n": gamma_n, "gamma_t": gamma_n}

    def contact(self) -> dict:
        """The contact model's constants and the time step (SI).

        Hooke: ``gamma_n`` is LAMMPS's damping per unit effective mass for a pair of
        mean grains, chosen for the normal restitution; the time step resolves the
        contact duration of the smallest pair with ``time_step_fraction``. Hertz: the
        time step resolves the elastic collision of the smallest pair at
        ``hertz_reference_speed_m_s`` (:meth:`hertz_duration`; damping lengthens it)."""
        if self.contact_law in HERTZ_LAWS:
            duration = self.hertz_duration(self.grain_diameter_min_m,
                                           self.hertz_reference_speed_m_s)
            out = {"young_modulus_pa": self.young_modulus_pa,
                   "poisson_ratio": self.poisson_ratio, "restitution": self.restitution,
                   "time_step": self.time_step_fraction * duration,
                   "contact_duration": duration}
            if self.contact_law == "hertz_viscoelastic":
                out.update(self.viscoelastic_constants())
            return out
        d = self.grain_diameter_m
        mass = self.grain_density_kg_m3 * math.pi / 6.0 * d**3
        m_eff = 0.5 * mass
        log_e = math.log(self.restitution)
        zeta = -log_e / math.sqrt(math.pi**2 + log_e**2)
        omega = math.sqrt(self.normal_stiffness_n_m / m_eff)
        gamma_n = 2.0 * zeta * omega
        small = self.grain_density_kg_m3 * math.pi / 6.0 * self.grain_diameter_min_m**3
        omega_small = math.sqrt(self.normal_stiffness_n_m / (0.5 * small))
        duration = math.pi / (omega_small * math.sqrt(1.0 - zeta**2))
        return {"k_n": self.normal_stiffness_n_m, "k_t": 2.0 / 7.0 * self.normal_stiffness_n_m,
                "gamma_n": gamma_n, "gamma_t": 0.5 * gamma_n,
                "time_step": self.time_step_fraction * duration,
                "contact_duration": duration}


def viscoelastic_restitution(beta: float, steps: int = 4000) -> float:
    """The restitution of a head-on collision under ``x'' = -x^(3/2) - beta sqrt(x) x'``
    from ``x = 0``, ``x' = 1`` (the viscoelastic Hertz contact of
    :meth:`Material.viscoelastic_constants` in units of the collision's own overlap and
    time, ``t0 = (m* / (k_n sqrt(R*)))^(2/5) v^(-1/5)``, so that its restitution depends
    on ``beta = gamma_n sqrt(R* v) t0^(3/2)`` alone): ``-x'`` where ``x`` returns to 0,
    by fourth-order Runge-Kutta (the elastic collision lasts 3.218 of these units:
    Johnson's 2.87 ``(m*^2 / (R* E*^2 v))^(1/5)``)."""
    def accel(x, u):
        root = math.sqrt(max(x, 0.0))
        return -root * (x + beta * u)

    h = 8.0 / steps
    x, u = 0.0, 1.0
    for _ in range(4 * steps):
        k1x, k1u = u, accel(x, u)
        k2x, k2u = u + 0.5 * h * k1u, accel(x + 0.5 * h * k1x, u + 0.5 * h * k1u)
        k3x, k3u = u + 0.5 * h * k2u, accel(x + 0.5 * h * k2x, u + 0.5 * h * k2u)
        k4x, k4u = u + h * k3u, accel(x + h * k3x, u + h * k3u)
        x_new = x + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        u_new = u + h / 6.0 * (k1u + 2 * k2u + 2 * k3u + k4u)
        if x_new <= 0.0 < x:
            return -(u + (u_new - u) * x / (x - x_new))  # the speed where x crosses 0
        x, u = x_new, u_new
    raise ValueError(f"viscoelastic_restitution: beta = {beta} does not part the grains")


@functools.cache
def viscoelastic_damping(restitution: float) -> float:
    """The ``beta`` of :func:`viscoelastic_restitution` that gives ``restitution``
    (bisection to 1e-10)."""
    if not 0.0 < restitution < 1.0:
        raise ValueError(f"restitution must lie in (0, 1), got {restitution}")
    low, high = 0.0, 1.0
    while viscoelastic_restitution(high) > restitution:
        low, high = high, 2.0 * high
    while high - low > 1e-10 * high:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if viscoelastic_restitution(mid) > restitution else (low, mid)
    return 0.5 * (low + high)


@dataclass(frozen=True)
class Bed:
    """A poured and settled bed, prepared once and reused by every series in it."""

    name: str
    shape: str  # "periodic" (unbounded stand-in) or "cylinder"
    width_m: float  # periodic box side, or the container's inner diameter D
    height_m: float  # fill height (grains poured for this height at phi ~ 0.6)
    seed: int = 1
    resettle_from: str = ""
    """A prepared bed to start from instead of pouring (``<bed>.restart.gz`` with its
    ``<bed>.json`` beside it, the path relative to the spec): settled again under
    this spec's contacts, so that several contact models share one preparation."""

    @property
    def container_diameter_m(self) -> float:
        """D for the data set: the cylinder's, or infinite for a periodic bed."""
        return self.width_m if self.shape == "cylinder" else math.inf


@dataclass(frozen=True)
class Series:
    """One virtual experiment: an impactor driven into a bed by repeated blows."""

    id: str
    bed: str
    impactor_diameter_m: float
    impactor_mass_kg: float
    hammer_mass_kg: float
    drop_height_m: float
    initial_depth_m: float
    blows: int = 30


@dataclass(frozen=True)
class Campaign:
    material: Material
    beds: dict[str, Bed]
    series: tuple[Series, ...]
    source: str = "<memory>"
    floor_margin_grains: float = 5.0  # a series stops when its tip is this close to the floor
    max_blow_time_s: float = 0.4  # a blow that has not come to rest by then is a failure
    rest_speed_m_s: float = 2e-3  # with a stable position (engine.blow): at rest
    relaxation_time_s: float = 0.01  # damping time of the drag to rest; 0: no drag
    rest_check_s: float = 0.0  # > 0: every rest_check_every-th blow runs this much longer
    rest_check_every: int = 5
    # the force trace (blow.TRACE_EVERY_S apart): "sampled", the step at each interval's
    # end (too coarse once a grain contact is shorter than the interval: the energy
    # check falls); "averaged", the mean over every step of each interval
    trace: str = "sampled"
    first_stop_after_s: float = 1e-3  # the first stop is looked for from this time on ...
    stop_check_s: float = 2.5e-4  # ... every this long (penetration_seconds' resolution)
    # > 0: a blow ends this long after its first stop, if the impactor is then slower
    # than the rest speed (else by the rest rule); 0: by the rest rule (blow.py)
    end_after_stop_s: float = 0.0
    # how the impactor is put in at z0 (series.py): "delete", the grains in its way
    # deleted; "push", driven down from above the surface at push_speed_m_s
    insertion: str = "delete"
    push_speed_m_s: float = 0.1


TRACES = ("sampled", "averaged")
"""The force trace's kinds (``[run] trace``)."""
INSERTIONS = ("delete", "push")
"""How the impactor is put into the bed (``[run] insertion``)."""


def _build(cls, table: dict, where: str):
    known = {f.name for f in fields(cls)}
    unknown = set(table) - known
    if unknown:
        raise SpecError(f"{where}: unknown key(s) {sorted(unknown)} (known: {sorted(known)})")
    try:
        return cls(**table)
    except TypeError as err:
        raise SpecError(f"{where}: {err}") from None


def _one_of(value, choices, where: str, name: str):
    if value not in choices:
        raise SpecError(f"{where}: {name} must be one of {list(choices)}, got {value!r}")


def _positive(value, where: str, name: str):
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise SpecError(f"{where}: {name} must be a positive number, got {value!r}")


def load_campaign(path) -> Campaign:
    """Read and check a campaign spec; raise :class:`SpecError` naming the entry."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: spec file not found")
    try:
        raw = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SpecError(f"{path}: not a readable TOML file ({err})") from None
    unknown = set(raw) - {"material", "bed", "series", "run"}
    if unknown:
        raise SpecError(f"{path}: unknown table(s) {sorted(unknown)}")
    material = _build(Material, raw.get("material", {}), f"{path} [material]")
    _one_of(material.contact_law, CONTACT_LAWS, f"{path} [material]", "contact_law")
    for f in fields(Material):
        if f.name != "contact_law":
            _positive(getattr(material, f.name), f"{path} [material]", f.name)
    if not material.poisson_ratio < 0.5:
        raise SpecError(f"{path} [material]: poisson_ratio must be in (0, 0.5)")
    if not material.grain_diameter_min_m <= material.grain_diameter_max_m:
        raise SpecError(f"{path} [material]: grain_diameter_min_m > grain_diameter_max_m")
    if not 0 < material.restitution < 1:
        raise SpecError(f"{path} [material]: restitution must be in (0, 1)")
    beds = {}
    for k, table in enumerate(raw.get("bed", [])):
        bed = _build(Bed, table, f"{path} [[bed]] #{k + 1}")
        where = f"{path} bed {bed.name!r}"
        if bed.shape not in ("periodic", "cylinder"):
            raise SpecError(f"{where}: shape must be 'periodic' or 'cylinder'")
        _positive(bed.width_m, where, "width_m")
        _positive(bed.height_m, where, "height_m")
        if bed.name in beds:
            raise SpecError(f"{where}: duplicate bed name")
        beds[bed.name] = bed
    series, ids = [], set()
    for k, table in enumerate(raw.get("series", [])):
        s = _build(Series, table, f"{path} [[series]] #{k + 1}")
        where = f"{path} series {s.id!r}"
        if s.id in ids:
            raise SpecError(f"{where}: duplicate series id")
        ids.add(s.id)
        if s.bed not in beds:
            raise SpecError(f"{where}: unknown bed {s.bed!r} (beds: {sorted(beds)})")
        for name in ("impactor_diameter_m", "impactor_mass_kg", "hammer_mass_kg",
                     "drop_height_m", "initial_depth_m", "blows"):
            _positive(getattr(s, name), where, name)
        bed = beds[s.bed]
        ratio = s.impactor_diameter_m / material.grain_diameter_m
        if ratio < 6:
            raise SpecError(f"{where}: d/d_g = {ratio:.1f} is too coarse (at least 6)")
        if bed.shape == "cylinder" and s.impactor_diameter_m >= bed.width_m:
            raise SpecError(f"{where}: impactor not narrower than the container")
        if s.initial_depth_m >= bed.height_m:
            raise SpecError(f"{where}: initial depth below the bed's floor")
        series.append(s)
    if not series:
        raise SpecError(f"{path}: no [[series]] to run")
    run = raw.get("run", {})
    extra = _build(_RunOptions, run, f"{path} [run]")
    for name in ("max_blow_time_s", "rest_speed_m_s", "rest_check_every"):
        _positive(getattr(extra, name), f"{path} [run]", name)
    _one_of(extra.trace, TRACES, f"{path} [run]", "trace")
    _positive(extra.stop_check_s, f"{path} [run]", "stop_check_s")
    _positive(extra.push_speed_m_s, f"{path} [run]", "push_speed_m_s")
    _one_of(extra.insertion, INSERTIONS, f"{path} [run]", "insertion")
    for name in ("relaxation_time_s", "rest_check_s", "first_stop_after_s", "end_after_stop_s"):
        value = getattr(extra, name)
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise SpecError(f"{path} [run]: {name} must be a number >= 0 (0: off), "
                            f"got {value!r}")
    return Campaign(material, beds, tuple(series), str(path), **extra.__dict__)


@dataclass(frozen=True)
class _RunOptions:
    floor_margin_grains: float = 5.0
    max_blow_time_s: float = 0.4
    rest_speed_m_s: float = 2e-3
    relaxation_time_s: float = 0.01
    rest_check_s: float = 0.0
    rest_check_every: int = 5
    trace: str = "sampled"
    first_stop_after_s: float = 1e-3
    stop_check_s: float = 2.5e-4
    end_after_stop_s: float = 0.0
    insertion: str = "delete"
    push_speed_m_s: float = 0.1


BLOW_DEFAULTS = {f.name: f.default for f in fields(_RunOptions)
                 if f.name in ("trace", "first_stop_after_s", "stop_check_s", "end_after_stop_s",
                               "insertion", "push_speed_m_s")}
"""The settings of a blow's measurement and end and of the impactor's insertion as the
first campaigns ran them: a state records one only where the spec changes it (older
states lack the keys)."""


__all__ = ["BLOW_DEFAULTS", "CONTACT_LAWS", "HERTZ_KEYS", "HERTZ_LAWS", "INSERTIONS", "TRACES",
           "Bed", "Campaign", "Material", "Series", "SpecError", "load_campaign",
           "viscoelastic_damping", "viscoelastic_restitution"]
