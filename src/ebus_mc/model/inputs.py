"""A cycle onto the step grid: the model's only input preparation (outside jit, NumPy)."""

from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np

from ..params import float_dtype
from .state import ModelInputs, SimConfig

#: What the model reads of a cycle: a ``cycles.core.Cycle`` (the model takes the object; the faces, the CLI
#: and ``ebus_mc.simulate``, turn names and files into one).
CYCLE_FIELDS = ("name", "time_s", "speed_mps", "grade_distance_m", "grade", "aux_power_w", "channels",
                "duration_s", "distance_m")


def as_cycle(cycle):
    """The cycle, checked to be a Cycle (``TypeError`` for a name, a path or anything else)."""
    if isinstance(cycle, (str, os.PathLike)):
        raise TypeError(f"cycle: the model takes a Cycle, not the name or path {str(cycle)!r}; read it with "
                        f"ebus_mc.cycles.load_cycle, or simulate it with ebus_mc.simulate, which takes names")
    if not all(hasattr(cycle, f) for f in CYCLE_FIELDS):
        raise TypeError(f"cycle: expected a Cycle, got {type(cycle).__name__}")
    return cycle


def prepare_inputs(cycle, config: SimConfig, n_steps: int | None = None,
                   active_s: float | None = None) -> ModelInputs:
    """Resample a cycle onto the step grid (explicit linear interpolation) and block it.

    ``cycle`` is a ``cycles.core.Cycle``. ``n_steps`` pads (standstill,
    inactive) to a common length so cycles of a batch share one grid. ``active_s``: the duration of
    the cycle's real part when it was padded already (``cycles.core.pad_cycles``); the steps after it
    are standstill and inactive too.
    """
    cycle = as_cycle(cycle)
    dt, spb = config.dt, config.steps_per_block
    n_cycle = int(math.floor((cycle.duration_s if active_s is None else active_s) / dt + 1e-9))
    n = n_cycle if n_steps is None else int(n_steps)
    if n < n_cycle:
        raise ValueError(f"n_steps={n} is shorter than cycle {cycle.name!r} ({n_cycle} steps)")
    n_blocks = -(-n // spb)
    total = n_blocks * spb
    t = cycle.time_s[0] + dt * np.arange(total + 1)
    speed = np.interp(t, cycle.time_s, cycle.speed_mps)  # held at its last value past the end
    cycle_distance = float(np.sum(0.5 * (speed[:n_cycle] + speed[1:n_cycle + 1])) * dt)  # as the model integrates
    accel = np.diff(speed) / dt
    speed = speed[:-1]
    inside = np.arange(total) < n_cycle
    speed = np.where(inside, speed, 0.0)  # padding: standstill, inactive
    accel = np.where(inside, accel, 0.0)
    if cycle.coast is not None:  # coasting: command -1 m/s is the model's "no driver" marker
        coast = np.interp(t[:-1], cycle.time_s, np.asarray(cycle.coast, float)) > 0.5
        speed = np.where(coast, -1.0, speed)
        accel = np.where(coast, 0.0, accel)
    active = inside.astype(np.float32)
    if cycle.aux_power_w is not None:
        aux = np.interp(t[:-1], cycle.time_s, cycle.aux_power_w)
    else:
        aux = np.full(total, np.nan)  # NaN = "use the parameter constant" (resolved in simulate)
    aux = np.where(active > 0, aux, 0.0)
    grade, elevation, dx = grade_table(cycle)
    shape = (n_blocks, spb)
    f32 = lambda a: jnp.asarray(np.asarray(a, dtype=float_dtype()))  # converted on the host (no kernel to compile)
    varying = {key: None if x is None else f32(x.reshape(shape))
               for key, x in _channel_inputs(cycle, t[:-1]).items()}
    return ModelInputs(speed_cmd=f32(speed.reshape(shape)), accel_cmd=f32(accel.reshape(shape)),
                       aux_base_w=f32(aux.reshape(shape)), active=f32(active.reshape(shape)),
                       grade=f32(grade), elevation=f32(elevation), grade_dx=f32(dx),
                       initial_speed=f32(float(cycle.speed_mps[0])), cycle_distance_m=f32(cycle_distance),
                       **varying)


def _channel_inputs(cycle, t_steps: np.ndarray) -> dict:
    """The per-step inputs a mission's channels give: passengers and grid held from sample to sample
    (they change at events), ambient temperature interpolated; None for a channel the cycle lacks."""
    ch = {k: v for k, v in (cycle.channels or {}).items() if np.all(np.isfinite(np.asarray(v, float)))}

    def held(x):
        idx = np.clip(np.searchsorted(cycle.time_s, t_steps, side="right") - 1, 0, cycle.time_s.size - 1)
        return np.asarray(x, float)[idx]

    return {"passengers": held(ch["passengers"]) if "passengers" in ch else None,
            "ambient_c": np.interp(t_steps, cycle.time_s, ch["ambient_temperature_c"])
            if "ambient_temperature_c" in ch else None,
            "grid": held(ch["grid_available"]) if "grid_available" in ch else None}


def grade_table(cycle, max_points: int = 20000, fixed_dx: float | None = None, n_points: int | None = None):
    """Grade and elevation on a uniform distance grid covering the route plus 20 % margin.

    ``fixed_dx``/``n_points`` force a grid, so the cycles of a batch share one shape.
    """
    x, g = np.asarray(cycle.grade_distance_m, float), np.asarray(cycle.grade, float)
    if fixed_dx is None:
        length = max(float(x[-1]), cycle.distance_m, 1.0) * 1.2 + 10.0
        dx = max(1.0, length / max_points)
        grid = np.arange(0.0, length + dx, dx)
    else:
        dx = float(fixed_dx)
        grid = dx * np.arange(int(n_points))
    gg = np.interp(grid, x, g)
    elev = np.concatenate([[0.0], np.cumsum(0.5 * (gg[1:] + gg[:-1]) * dx)])
    return gg, elev, dx
