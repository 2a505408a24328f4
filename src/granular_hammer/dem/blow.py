"""One blow of the hammer in the DEM engine, measured through, and brought to rest.

A blow sets the velocity of impactor plus hammer to ``v_i = sqrt(2 g h) m_i / m``
(the paper's perfectly inelastic collision) and lets it penetrate. Throughout the
blow the engine samples the impactor's height, its velocity and the vertical force
of the grains on it (the total force on its spheres, less its weight and any drag
the protocol puts on it); from that trace each blow records, beside its rest depth:

- ``deepest_m``: the deepest tip depth reached, and ``rebound``: deepest minus rest;
- ``penetration_seconds``: the time to that first stop (or until it creeps down
  slower than the rest speed);
- ``peak_force_n`` and ``force_at_deepest_n`` (mean over the samples within
  :data:`AT_DEEPEST_S` of the deepest point, where the impactor is still);
- ``impulse_loading_n_s`` and ``work_loading_j``: the grains' impulse on the impactor
  and the work they take from it from the start of the blow to the deepest point;
- ``work_returned_j``: the work the grains do on it from the deepest point to rest
  (positive: energy given back, elastically, as the bed pushes it up);
- ``energy_check``: ``work_loading_j`` over the impactor's loss of kinetic and
  potential energy to the deepest point (1 when the trace resolves the blow);
- ``surface_near_m``, ``surface_far_m``: the free surface after the blow next to the
  impactor and away from it (the heave is the first minus the surface before the
  impactor went in);
- ``first_stop_depth_m`` and ``shallowest_after_stop_m``: the tip depth at the first
  stop and the least depth from there to rest (``None`` for blows run before they
  existed): a tip that bounced rose above its rest after the stop, one that sank on
  stopped above its rest and stayed below that stop;
- ``depth_after_stop_m``: the tip depth :data:`STOP_LAGS_S` after the first stop, keyed
  by the lag (``"10 ms"``; the last sample at or before it; ``None`` where the blow had
  come to rest before it, and in place of the record for blows run before it existed):
  what the rest depth would have been under a rule that ends a blow that long after
  its first stop, to be set against the rest rule's own depth (issue 37.5: a cheaper
  end of the blow).

How the blow comes to rest is the protocol (the spec's ``relaxation_time_s``):

- ``0``: by the grains' own dissipation (restitution and friction), nothing added;
- ``tau > 0``: from the first stop on, a viscous drag of damping time ``tau`` on every
  body (the first campaign's rule; its rest depth moves with ``tau``).

Either way the blow ends when the impactor is still (the rest rule): over each of two
consecutive windows of :data:`STILL_WINDOW` its height spans less than
:data:`STILL_DISPLACEMENT` and its speed stays below the spec's rest speed. With
``end_after_stop_s > 0`` in the spec it ends instead that long after the first stop,
where the impactor is then slower than the rest speed (else the rest rule ends it;
``ended_after_stop`` records which, per blow): the cheaper end of issue 37.5, chosen
from ``depth_after_stop_m`` of series run to rest. ``rest_check_s > 0`` in the spec
checks whichever rule ended the blow: every ``rest_check_every``-th blow then runs on
that much longer and records how far the impactor moved after the rule had stopped it
(``rest_shift_m``).
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from granular_hammer.dem.lammps import GRAIN, GRAVITY, IMPACTOR, axis_offsets, sphere_arrays
from granular_hammer.dem.spec import Campaign, Series

STILL_WINDOW = 5e-3
"""[s]: the impactor is at rest when its height spans less than
:data:`STILL_DISPLACEMENT` over each of two consecutive windows this long."""
STILL_DISPLACEMENT = 1e-6
"""[m] (a mean speed of 0.2 mm/s over the window)."""
SUB_WINDOWS = 10
"""Samples of height and speed per window for the rest rule (an oscillation shorter
than a window is seen through them, not only at the window's ends)."""
TRACE_EVERY_S = 1e-5
"""[s] between samples of the force trace (a few per grain contact)."""
AT_DEEPEST_S = 1e-4
"""[s]: the force at the deepest point is the mean over this span around it."""
STOP_LAGS_S = (2.5e-3, 5e-3, 1e-2, 2e-2, 4e-2)
"""[s] after the first stop at which ``depth_after_stop_m`` reads the tip depth."""


class BlowFailed(RuntimeError):
    """The impactor did not come to rest within the allowed time."""


def impact_velocity(series: Series) -> float:
    """``v_i = sqrt(2 g h) m_i / (m_0 + m_i)``: the hammer's momentum shared."""
    m = series.impactor_mass_kg + series.hammer_mass_kg
    return math.sqrt(2 * GRAVITY * series.drop_height_m) * series.hammer_mass_kg / m


def blow(lmp, campaign: Campaign, series: Series, state: dict) -> float:
    """One blow (see the module's docstring); appends its records to ``state`` and
    returns the new rest depth of the tip below the initial free surface [m]."""
    material = campaign.material
    dt = material.contact()["time_step"]
    mass = series.impactor_mass_kg + series.hammer_mass_kg
    started = time.perf_counter()
    every = max(1, round(TRACE_EVERY_S / dt))
    with tempfile.TemporaryDirectory() as scratch:
        trace_path = Path(scratch) / "trace.txt"
        lmp.command(f"velocity imp set 0 0 {-impact_velocity(series):.10g} units box")
        lmp.command("fix body imp rigid single force * off off on torque * off off off")
        # sampled: the step at each interval's end; averaged: the mean over its steps
        spacing, repeat = (1, every) if campaign.trace == "averaged" else (every, 1)
        lmp.command(f"fix trace all ave/time {spacing} {repeat} {every} v_zc v_vz v_fz "
                    f"file {trace_path}")
        runner = _Runner(lmp, dt, campaign, series, state)
        try:
            runner.penetrate()
            drag = runner.start_relaxation(mass)
            early = runner.to_rest()
            check = (campaign.rest_check_s > 0
                     and (state["blows_done"] + 1) % campaign.rest_check_every == 0)
            z_rest = runner.z()
            steps_at_rest = runner.steps
            if check:
                runner.run_for(campaign.rest_check_s)
        finally:
            for fix in ("relax", "trace", "body"):
                if lmp.has_id("fix", fix):
                    lmp.command(f"unfix {fix}")
        trace = _read_trace(trace_path, dt)
    xcm = runner.z()
    record = measure(trace, mass, GRAVITY, drag, runner.penetration_s,
                     impact_velocity(series), steps_at_rest * dt)
    depth = tip_depth(state, xcm)
    deepest = tip_depth(state, record.pop("z_deepest"))
    state["blows_done"] += 1
    state["depths_m"].append(depth)
    state["blow_seconds"].append(runner.steps * dt)
    state.setdefault("penetration_seconds", []).append(runner.penetration_s)
    state.setdefault("deepest_m", []).append(deepest)
    for name, value in record.items():
        state.setdefault(name, []).append(value)
    state.setdefault("rest_shift_m", []).append(xcm - z_rest if check else None)
    if campaign.end_after_stop_s > 0:
        _append_after_gap(state, "ended_after_stop", early)
    at_stop, highest = around_first_stop(trace, runner.penetration_s, steps_at_rest * dt)
    _append_after_gap(state, "first_stop_depth_m", tip_depth(state, at_stop))
    _append_after_gap(state, "shallowest_after_stop_m", tip_depth(state, highest))
    heights = heights_after(trace, runner.penetration_s, steps_at_rest * dt)
    _append_after_gap(state, "depth_after_stop_m",
                      {f"{1e3 * lag:g} ms": None if z is None else tip_depth(state, z)
                       for lag, z in zip(STOP_LAGS_S, heights, strict=True)})
    near, far = surface_near_and_far(lmp, campaign, series, state)
    state.setdefault("surface_near_m", []).append(near)
    state.setdefault("surface_far_m", []).append(far)
    state["steps"].append(runner.steps)
    state["wall_clock_s"].append(time.perf_counter() - started)
    return depth


def _append_after_gap(state: dict, name: str, value) -> None:
    """Append this blow's ``value`` to the record ``name``, first ``None`` for the blows
    run before the record existed (``blows_done`` counts this blow already)."""
    record = state.setdefault(name, [])
    record.extend([None] * (state["blows_done"] - 1 - len(record)))
    record.append(value)


class _Runner:
    """The phases of a blow on a LAMMPS instance, counting steps."""

    def __init__(self, lmp, dt, campaign, series, state):
        self.lmp, self.dt, self.campaign, self.series, self.state = (lmp, dt, campaign,
                                                                     series, state)
        self.steps = 0
        self.penetration_s = math.nan
        self.window = max(SUB_WINDOWS, int(STILL_WINDOW / dt))

    def z(self) -> float:
        return float(self.lmp.extract_variable("zc"))

    def vz(self) -> float:
        return float(self.lmp.extract_variable("vz"))

    def run(self, steps: int, setup: bool = True) -> None:
        self.lmp.command(f"run {steps} pre {'yes' if setup else 'no'} post no")
        self.steps += steps

    def fail(self, speed: float):
        raise BlowFailed(f"series {self.series.id!r}, blow {self.state['blows_done'] + 1}: the "
                         f"impactor still moves at {speed:.3g} m/s after "
                         f"{self.campaign.max_blow_time_s} s")

    def penetrate(self) -> None:
        """Until the impactor first stops going down (looked for every
        ``stop_check_s`` from ``first_stop_after_s`` on: 0.25 ms and 1 ms by default,
        so that a stiff blow's first stop reads 1.25 ms), or goes down slower than the
        rest speed (a bed that creeps under it)."""
        chunk = max(1, int(self.campaign.stop_check_s / self.dt))
        setup = True
        while True:
            self.run(chunk, setup)
            setup = False
            if (self.vz() >= -self.campaign.rest_speed_m_s
                    and self.steps * self.dt > self.campaign.first_stop_after_s):
                break
            if self.steps * self.dt > self.campaign.max_blow_time_s:
                self.fail(abs(self.vz()))
        self.penetration_s = self.steps * self.dt

    def start_relaxation(self, mass: float) -> float:
        """Put on the protocol's drag, if any; returns the drag coefficient on the
        impactor as a whole [kg/s] (0 without)."""
        tau = self.campaign.relaxation_time_s
        if tau <= 0:
            return 0.0
        material = self.campaign.material
        grain_mass = material.grain_density_kg_m3 * math.pi / 6 * material.grain_diameter_m**3
        gamma = grain_mass / tau
        atom_mass = mass / self.state["impactor_spheres"]
        self.lmp.command(f"fix relax all viscous {gamma:.8g} scale {IMPACTOR} "
                         f"{atom_mass / grain_mass:.8g}")
        return mass / tau

    def to_rest(self) -> bool:
        """Bring the blow to its end (see the module's docstring); True where the
        spec's ``end_after_stop_s`` ended it, False where the rest rule did."""
        lag = self.campaign.end_after_stop_s
        if lag > 0:
            self.run_for(lag)
            if abs(self.vz()) < self.campaign.rest_speed_m_s:
                return True
        self.until_still()
        return False

    def until_still(self) -> None:
        sub = max(1, self.window // SUB_WINDOWS)
        still, setup = 0, True
        while True:
            heights, fastest = [self.z()], 0.0
            for _ in range(SUB_WINDOWS):
                self.run(sub, setup)
                setup = False
                heights.append(self.z())
                fastest = max(fastest, abs(self.vz()))
            span = max(heights) - min(heights)
            still = still + 1 if (span < STILL_DISPLACEMENT
                                  and fastest < self.campaign.rest_speed_m_s) else 0
            if still >= 2:
                return
            if self.steps * self.dt > self.campaign.max_blow_time_s:
                self.fail(fastest)

    def run_for(self, seconds: float) -> None:
        self.run(max(1, int(seconds / self.dt)))


def _read_trace(path: Path, dt: float) -> np.ndarray:
    """The trace as rows (t [s] from the blow's start, z, vz, F_z total), one per step
    sampled (a step written twice, by a run's setup, kept once)."""
    data = np.loadtxt(path, comments="#", ndmin=2)
    steps, first = np.unique(data[:, 0], return_index=True)
    data = data[first]
    t = (data[:, 0] - data[0, 0]) * dt
    return np.column_stack([t, data[:, 1:4]])


def tip_depth(state: dict, height: float) -> float:
    """The tip's depth below the initial free surface [m] when the impactor's centre of
    mass is at ``height``."""
    return state["surface_m"] - (state["tip0_z_m"] + (height - state["xcm0_z_m"]))


def around_first_stop(trace: np.ndarray, stop_s: float, rest_s: float) -> tuple[float, float]:
    """The impactor's height (trace rows t, z, ...) at its first stop (the last sample at
    or before ``stop_s``) and the highest it reached from there to ``rest_s``: whether
    the tip rose off the bed after the stop and fell back (the highest above the rest)
    or sank on from it (the stop above the rest, nothing higher after it)."""
    t, z = trace[:, 0], trace[:, 1]
    i = max(int(np.searchsorted(t, stop_s, side="right")) - 1, 0)
    after = z[i:][t[i:] <= rest_s]
    return float(z[i]), float(np.max(after)) if after.size else float(z[i])


def heights_after(trace: np.ndarray, stop_s: float, rest_s: float) -> list:
    """The impactor's height (trace rows t, z, ...) :data:`STOP_LAGS_S` after the first
    stop at ``stop_s``: the last sample at or before each lag, ``None`` for a lag past
    ``rest_s`` (the blow was over by then)."""
    t, z = trace[:, 0], trace[:, 1]
    out = []
    for lag in STOP_LAGS_S:
        at = stop_s + lag
        i = int(np.searchsorted(t, at, side="right")) - 1
        out.append(float(z[i]) if at <= rest_s and i >= 0 else None)
    return out


def measure(trace: np.ndarray, mass: float, gravity: float, drag: float, drag_from_s: float,
            v_i: float, rest_s: float) -> dict:
    """What a blow's trace says (rows t, z, vz, F_total; see the module docstring).

    The grains' force is the total force on the impactor's spheres plus its weight
    ``mass * gravity`` plus the protocol's drag ``drag * vz`` (on from
    ``drag_from_s``). The loading phase runs from the start to the deepest sample;
    the unloading phase from there to ``rest_s``."""
    t, z, v, total = trace.T
    deepest = int(np.argmin(z))
    drag_on = t > drag_from_s
    grains = total + mass * gravity + np.where(drag_on, drag * v, 0.0)
    load = slice(0, deepest + 1)
    unload = (t >= t[deepest]) & (t <= rest_s)
    near = np.abs(t - t[deepest]) <= AT_DEEPEST_S
    loss = 0.5 * mass * v_i**2 + mass * gravity * (z[0] - z[deepest])
    work_loading = -float(np.trapezoid(grains[load] * v[load], t[load]))
    return {"z_deepest": float(z[deepest]),
            "peak_force_n": float(np.max(grains)),
            "force_at_deepest_n": float(np.mean(grains[near])),
            "impulse_loading_n_s": float(np.trapezoid(grains[load], t[load])),
            "work_loading_j": work_loading,
            "work_returned_j": float(np.trapezoid(grains[unload] * v[unload], t[unload])),
            "energy_check": work_loading / loss if loss > 0 else math.nan}


def surface_near_and_far(lmp, campaign: Campaign, series: Series, state: dict):
    """The free surface after a blow [m above the floor]: next to the impactor
    (grains whose centre lies d/2 + d_g to d/2 + 3 d_g from its axis) and away from
    it (beyond d/2 + 5 d_g; in a cylinder, less the two grains at the wall). Each is
    the median, over lateral cells of two grain diameters, of the top of the highest
    grain in the cell (as the bed's surface is measured)."""
    bed = campaign.beds[series.bed]
    d_g = campaign.material.grain_diameter_m
    x, r, kind = sphere_arrays(lmp)
    grain = kind == GRAIN
    x, r = x[grain], r[grain]
    dx, dy = axis_offsets(x, bed)
    wall = math.inf if bed.shape == "periodic" else 0.5 * bed.width_m - 2 * d_g
    rho = np.hypot(dx, dy)
    a = 0.5 * series.impactor_diameter_m
    return (_cell_median_top(dx, dy, x[:, 2] + r, (rho >= a + d_g) & (rho < a + 3 * d_g),
                             2 * d_g),
            _cell_median_top(dx, dy, x[:, 2] + r, (rho >= a + 5 * d_g) & (rho < wall),
                             2 * d_g))


def _cell_median_top(dx, dy, top, sel, cell) -> float:
    if not np.any(sel):
        return math.nan
    ij = np.floor(np.column_stack([dx[sel], dy[sel]]) / cell).astype(int)
    keys = ij[:, 0] * 100003 + ij[:, 1]
    order = np.argsort(keys)
    keys, tops = keys[order], top[sel][order]
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    return float(np.median(np.maximum.reduceat(tops, starts)))


__all__ = ["AT_DEEPEST_S", "BlowFailed", "STILL_DISPLACEMENT", "STILL_WINDOW", "around_first_stop",
           "blow", "impact_velocity", "measure", "surface_near_and_far"]
