"""The drive-cycle type shared by readers, the synthesizer and the model.

A ``Cycle`` is the commanded mission: the virtual driver's speed command
against time, the road grade against *position along the route* (a bus meets
a hill where it is, not when), an optional auxiliary-power trace against time,
and stop markers. Grade given against time in a file is mapped to position
along the commanded trajectory when read; the model then looks grade up at
the position the simulated bus has actually reached.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


class CycleError(ValueError):
    """A cycle file or array is invalid (message names file, column, row and value)."""


@dataclasses.dataclass(frozen=True)
class Cycle:
    name: str
    time_s: np.ndarray            # (n,) strictly increasing, starts at 0
    speed_mps: np.ndarray         # (n,) speed command, >= 0
    grade_distance_m: np.ndarray  # (m,) strictly increasing positions along the route, starts at 0
    grade: np.ndarray             # (m,) road grade rise/run at those positions
    aux_power_w: np.ndarray | None = None  # (n,) auxiliary power on time_s, or None (use parameters)
    stop: np.ndarray | None = None         # (n,) bool, True where a planned stop (dwell) begins
    coast: np.ndarray | None = None        # (n,) bool, True where the driver neither drives nor brakes
                                           # (coast-down tests); the speed command is then ignored
    source: str = ""                        # file path, or how it was synthesized
    synthesized: bool = False
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)
    channels: dict[str, np.ndarray] | None = None  # measured per-sample inputs on time_s (a measured mission),
                                                   # see CHANNELS; None for a plain drive cycle

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        return float(np.trapezoid(self.speed_mps, self.time_s))

    def elevation_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(distance_m, elevation_m) integrated from the grade profile, 0 at the start."""
        x, g = self.grade_distance_m, self.grade
        if x.size < 2:
            return x, np.zeros_like(x)
        rise = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(x))])
        return x, rise


#: Per-sample channels a Cycle may carry (a measured mission), name -> unit and meaning. The model reads
#: ``passengers`` (payload = count x vehicle.passenger_mass_kg), ``ambient_temperature_c`` (air density and
#: HVAC) and ``grid_available`` (supply from the line); ``measured_power_w`` is a reference, never an input.
CHANNELS = {
    "passengers": "count on board, held between stop events",
    "ambient_temperature_c": "degC, ambient air temperature",
    "grid_available": "0/1, the bus draws from the overhead line",
    "door_open": "0/1, a door is open",
    "measured_power_w": "W, the vehicle's measured electric demand (reference channel)",
    "measured_traction_force_n": "N at the wheels, the bus's own traction force, negative while braking "
                                 "electrically (reference channel, optional)",
    "measured_brake_pressure_pa": "Pa, the friction brakes' pressure (reference channel, optional)",
}


def flat_grade() -> tuple[np.ndarray, np.ndarray]:
    return np.array([0.0, 1.0]), np.array([0.0, 0.0])


def grade_by_distance_from_time(time_s: np.ndarray, speed_mps: np.ndarray, grade_t: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
    """Map grade sampled against time onto position along the commanded trajectory.

    Standstill samples (no distance gained) are merged into the sample that
    reached that position first.
    """
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed_mps[1:] + speed_mps[:-1]) * np.diff(time_s))])
    keep = np.concatenate([[True], np.diff(dist) > 1e-9])
    x, g = dist[keep], np.asarray(grade_t, dtype=float)[keep]
    if x.size < 2:
        return flat_grade()
    return x, g


# ---------------------------------------------------------------------------
# Compatible extensions (helpers used by io, synth, stats, plot and the engine)
# ---------------------------------------------------------------------------

def cumulative_distance_m(time_s: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """Position along the commanded trajectory at each sample (trapezoid rule), 0 at the start."""
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    if t.size < 2:
        return np.zeros_like(t)
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])


def position_m(cycle: Cycle) -> np.ndarray:
    """Commanded position (m) at each of ``cycle.time_s``."""
    return cumulative_distance_m(cycle.time_s, cycle.speed_mps)


def grade_at(cycle: Cycle, distance_m: np.ndarray | float) -> np.ndarray:
    """Grade at positions along the route (linear interpolation, held beyond the table's ends)."""
    return np.interp(np.asarray(distance_m, dtype=float), cycle.grade_distance_m, cycle.grade)


def elevation_at(cycle: Cycle, distance_m: np.ndarray | float) -> np.ndarray:
    """Elevation (m, 0 at the start) at positions along the route; the last grade holds beyond the table."""
    x, h = cycle.elevation_m()
    d = np.asarray(distance_m, dtype=float)
    out = np.interp(d, x, h)
    if x.size:
        beyond = d > x[-1]
        if np.any(beyond):
            out = np.where(beyond, h[-1] + cycle.grade[-1] * (d - x[-1]), out)
    return out


def elevation_at_time(cycle: Cycle) -> np.ndarray:
    """Elevation (m) at the commanded position of each time sample."""
    return elevation_at(cycle, position_m(cycle))


def sample_interval_s(cycle: Cycle) -> float:
    """The median time step of the cycle (s)."""
    return float(np.median(np.diff(cycle.time_s))) if cycle.time_s.size > 1 else 0.0


def resample(cycle: Cycle, dt_s: float) -> Cycle:
    """The cycle on a uniform time grid 0, dt, 2 dt, ... (linear interpolation of speed and aux).

    Explicit resampling (a user choice, never automatic): the grade stays by position and
    is untouched; stop markers move to the first new sample at or after the old
    marker. The last sample is at ``floor(duration / dt) * dt``.
    """
    if not dt_s > 0:
        raise CycleError(f"resample: dt_s must be > 0, got {dt_s!r}")
    n = int(np.floor(cycle.duration_s / dt_s + 1e-9)) + 1
    t = np.round(np.arange(n) * dt_s, 12)
    t0 = cycle.time_s[0]
    speed = np.interp(t + t0, cycle.time_s, cycle.speed_mps)
    aux = None if cycle.aux_power_w is None else np.interp(t + t0, cycle.time_s, cycle.aux_power_w)
    stop = None
    if cycle.stop is not None:
        stop = np.zeros(n, dtype=bool)
        idx = np.searchsorted(t + t0, cycle.time_s[np.asarray(cycle.stop, dtype=bool)] - 1e-9)
        stop[idx[idx < n]] = True
    meta = dict(cycle.meta)
    meta["resampled_dt_s"] = float(dt_s)
    return dataclasses.replace(cycle, time_s=t, speed_mps=speed, aux_power_w=aux, stop=stop, meta=meta)


def pad_cycles(cycles: list[Cycle], duration_s: float | None = None) -> tuple[list[Cycle], np.ndarray]:
    """Pad cycles that share one time step to one common time grid, for a batch.

    Every cycle must be sampled at the same uniform step (``resample`` first if
    not). Each is extended at its end with standstill (speed 0, aux 0, no stop
    markers, no coasting, measured channels held at their last value) up to
    ``duration_s`` (default: the longest). Returns the padded cycles, all with
    the identical ``time_s``, and ``valid`` of shape (n_cycles, n_samples), True
    on the original samples. The common grid keeps the longest cycle's own
    time stamps and extends them by whole steps, so cycles built on one grid
    (a synthesized batch) keep their samples exactly. A batched model must not
    integrate losses or auxiliary power where ``valid`` is False
    (``model.prepare_inputs(padded, config, active_s=original.duration_s)``
    marks those steps inactive). Grade tables stay per cycle (they are by
    position).
    """
    if not cycles:
        return [], np.zeros((0, 0), dtype=bool)
    dts = [sample_interval_s(c) for c in cycles]
    dt = dts[0]
    for c, d in zip(cycles, dts):
        steps = np.diff(c.time_s)
        if abs(d - dt) > 1e-9 * max(dt, 1.0) or np.any(np.abs(steps - dt) > 1e-6 * max(dt, 1.0)):
            raise CycleError(f"pad_cycles: cycle {c.name!r} is not on the common uniform step {dt:g} s "
                             f"(resample it first)")
    longest = max(c.duration_s for c in cycles)
    target = longest if duration_s is None else float(duration_s)
    if target < longest - 1e-9:
        raise CycleError(f"pad_cycles: duration_s={target:g} is shorter than the longest cycle ({longest:g} s)")
    n = int(np.round(target / dt)) + 1
    base = np.asarray(max(cycles, key=lambda c: c.time_s.size).time_s, dtype=float)
    t = np.concatenate([base, base[-1] + dt * np.arange(1, n - base.size + 1)])[:n]
    out, valid = [], np.zeros((len(cycles), n), dtype=bool)
    for i, c in enumerate(cycles):
        m = c.time_s.size
        valid[i, :m] = True
        speed = np.zeros(n)
        speed[:m] = c.speed_mps
        aux = None
        if c.aux_power_w is not None:
            aux = np.zeros(n)
            aux[:m] = c.aux_power_w
        stop = coast = None
        if c.stop is not None:
            stop = np.zeros(n, dtype=bool)
            stop[:m] = c.stop
        if c.coast is not None:
            coast = np.zeros(n, dtype=bool)
            coast[:m] = c.coast
        channels = None
        if c.channels is not None:
            channels = {k: np.concatenate([np.asarray(v), np.full(n - m, np.asarray(v)[-1])])
                        for k, v in c.channels.items()}
        meta = dict(c.meta)
        meta["valid_samples"] = int(m)
        meta["valid_duration_s"] = float(c.duration_s)
        out.append(dataclasses.replace(c, time_s=t.copy(), speed_mps=speed, aux_power_w=aux, stop=stop, coast=coast,
                                       channels=channels, meta=meta))
    return out, valid


def repeat(cycle: Cycle, times: int) -> Cycle:
    """The cycle driven ``times`` times in a row, as one cycle (a longer mission: each copy follows the last
    one sample interval later, its route continues where the last one ended, every per-sample channel and
    marker repeats). The speed should end where it starts (a mission ends and starts at standstill)."""
    if int(times) != times or times < 1:
        raise CycleError(f"repeat: times must be a whole number >= 1, got {times!r}")
    times = int(times)
    t = np.asarray(cycle.time_s, float) - float(cycle.time_s[0])
    step = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    length = float(position_m(cycle)[-1])
    x, g = np.asarray(cycle.grade_distance_m, float), np.asarray(cycle.grade, float)
    inner = x < length                       # the table up to the end of the route, then the next copy's
    xs, gs = [x[inner] + k * length for k in range(times)], [g[inner] for _ in range(times)]
    xs[-1], gs[-1] = x + (times - 1) * length, g
    tile = lambda a: None if a is None else np.concatenate([np.asarray(a)] * times)
    return dataclasses.replace(
        cycle, name=f"{cycle.name} x{times}", time_s=np.concatenate([t + k * (t[-1] + step) for k in range(times)]),
        speed_mps=tile(cycle.speed_mps), grade_distance_m=np.concatenate(xs), grade=np.concatenate(gs),
        aux_power_w=tile(cycle.aux_power_w), stop=tile(cycle.stop), coast=tile(cycle.coast),
        channels=None if cycle.channels is None else {k: tile(v) for k, v in cycle.channels.items()})
