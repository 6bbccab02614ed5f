"""Signal conditioning of measured missions: a logged trace onto model inputs (shared by every mission format).

How the channels become model inputs (``MissionOptions``)
    * time must increase strictly; speed must be finite. Speeds down to ``-0.5`` m/s are sensor noise at
      standstill and read as 0; a more negative speed is an error.
    * ``resample_s`` (default: keep the file's samples) puts the mission on a uniform grid by averaging each
      interval (bin means of the linearly interpolated signals), which also removes single-sample spikes of
      a faster logger: one 10 Hz sample implying 5 m/s2 becomes a 0.5 m/s2 bump at 1 s.
      ``speed_smoothing_s`` (default 0: off) is a centred moving average of the speed over that many seconds.
      After both, an acceleration beyond ``io.MAX_ACCEL_MPS2`` is an error that names these two options.
    * elevation: GNSS altitude gaps are interpolated linearly in time (held at the ends), the altitude is
      put on a 5 m distance grid (the mean of the samples in each bin; standstill drift collapses into one
      bin) and smoothed by a centred moving average over ``elevation_window_m`` (default 200 m: GNSS altitude
      scatters by metres sample to sample, which over the few metres a bus covers in a second would read as
      grades of tens of per cent; 200 m keeps a street's climb). The grade is the slope of that profile.
    * passengers: the count at each stop event is held until the next one (before the first event: the
      first count). Door, grid: 0/1, a missing sample holds the previous value.
    * ambient temperature: K -> degC; missing samples interpolated.
    * measured power: W, missing samples interpolated (count in ``meta``); never a model input.
    * stops: a stop begins where a door opens.
"""

from __future__ import annotations

# Lazy imports: start-up time: pandas loads only when a file is read

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..core import Cycle, CycleError, cumulative_distance_m
from ..io import MAX_ACCEL_MPS2

NEGATIVE_SPEED_NOISE_MPS = 0.5
ELEVATION_GRID_M = 5.0


@dataclasses.dataclass(frozen=True)
class MissionOptions:
    """How a measured trace is turned into model inputs (see the module docstring)."""

    resample_s: float | None = None      # uniform grid by interval means; None keeps the file's samples
    speed_smoothing_s: float = 0.0       # centred moving average of speed (s); 0 = off
    elevation_window_m: float = 200.0    # centred moving average of elevation over distance (m)
    elevation_cell_m: float = 0.0        # average GNSS altitude over the route's passes, cells of this size (m); 0 = off

    def __post_init__(self):
        if self.resample_s is not None and not (self.resample_s > 0 and math.isfinite(self.resample_s)):
            raise CycleError(f"mission option resample_s = {self.resample_s!r} must be a positive number of s")
        if not (self.speed_smoothing_s >= 0 and math.isfinite(self.speed_smoothing_s)):
            raise CycleError(f"mission option speed_smoothing_s = {self.speed_smoothing_s!r} must be >= 0 s")
        if not (self.elevation_window_m >= 0 and math.isfinite(self.elevation_window_m)):
            raise CycleError(f"mission option elevation_window_m = {self.elevation_window_m!r} must be >= 0 m")
        if not (self.elevation_cell_m >= 0 and math.isfinite(self.elevation_cell_m)):
            raise CycleError(f"mission option elevation_cell_m = {self.elevation_cell_m!r} must be >= 0 m")


class Rows:
    """Error messages naming the file, column, data row (1-based) and CSV line."""

    def __init__(self, path: Path, first_line: int | None):
        self.path, self.first_line = path, first_line

    def err(self, column: str | None, row0: int | None, msg: str) -> CycleError:
        where = ""
        if row0 is not None:
            where = f" row {row0 + 1}" + (f" (line {self.first_line + row0})" if self.first_line else "") + ":"
        col = f", column '{column}'" if column else ""
        return CycleError(f"mission file {self.path}{col}:{where} {msg}")


# ---------------------------------------------------------------------------------------------------------
# signal helpers (NumPy, outside the model)
# ---------------------------------------------------------------------------------------------------------

def fill_linear(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    if not ok.any():
        return x
    return np.interp(t, t[ok], x[ok])


def fill_hold(x: np.ndarray, first: float = 0.0) -> np.ndarray:
    """Forward fill; leading missing values take the first known value (or ``first``)."""
    x = np.asarray(x, float).copy()
    ok = np.isfinite(x)
    if not ok.any():
        return np.full_like(x, first)
    idx = np.where(ok, np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = x[idx]
    out[: int(np.argmax(ok))] = x[ok][0]
    return out


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples (odd), the window shrinking at the ends."""
    if n <= 1 or x.size < 2:
        return x.copy()
    n = n + 1 - n % 2
    half = n // 2
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(x.size)
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def bin_means(t: np.ndarray, x: np.ndarray, grid: np.ndarray, dt: float) -> np.ndarray:
    """Mean of the linear interpolant of x over [g - dt/2, g + dt/2] for each grid time g."""
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))])
    edges = np.clip(np.concatenate([grid - 0.5 * dt, [grid[-1] + 0.5 * dt]]), t[0], t[-1])
    c = np.interp(edges, t, cum)
    width = np.diff(edges)
    inner = (c[1:] - c[:-1]) / np.maximum(width, 1e-12)
    return np.where(width > 1e-12, inner, np.interp(grid, t, x))


def pass_mean_altitude(latitude_rad: np.ndarray, longitude_rad: np.ndarray, altitude_m: np.ndarray,
                       cell_m: float) -> np.ndarray:
    """Each sample's GNSS altitude replaced by the mean of every finite altitude measured in its square
    ``cell_m`` x ``cell_m`` cell of the ground (local east/north metres from latitude and longitude): on a
    route driven several times that averages the passes, whose altitude errors are partly independent,
    without smoothing the road's grade along it. NaN where a sample has no position or its cell no altitude."""
    lat, lon, h = (np.asarray(a, float) for a in (latitude_rad, longitude_rad, altitude_m))
    out = np.full_like(h, np.nan)
    pos = np.isfinite(lat) & np.isfinite(lon)
    if not pos.any():
        return out
    earth_m = 6.371e6
    north = earth_m * lat[pos]
    east = earth_m * np.cos(np.mean(lat[pos])) * lon[pos]
    cells = np.floor(np.stack([north, east], axis=1) / cell_m).astype(np.int64)
    _, cell = np.unique(cells, axis=0, return_inverse=True)
    cell = cell.reshape(-1)
    hp = h[pos]
    ok = np.isfinite(hp)
    sums = np.bincount(cell[ok], hp[ok], cell.max() + 1)
    counts = np.bincount(cell[ok], None, cell.max() + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out[pos] = np.where(counts[cell] > 0, sums[cell] / counts[cell], np.nan)
    return out


def elevation_profile(distance_m: np.ndarray, altitude_m: np.ndarray, window_m: float,
                      grid_m: float = ELEVATION_GRID_M) -> tuple[np.ndarray, np.ndarray]:
    """(x, elevation) on a uniform distance grid, smoothed over ``window_m`` (centred moving average)."""
    d = np.asarray(distance_m, float)
    h = np.asarray(altitude_m, float)
    n = max(int(np.ceil(d[-1] / grid_m)) + 1, 2)
    x = grid_m * np.arange(n)
    b = np.clip(np.rint(d / grid_m).astype(int), 0, n - 1)
    sums, counts = np.bincount(b, h, n), np.bincount(b, None, n)
    filled = counts > 0
    elev = np.interp(x, x[filled], sums[filled] / counts[filled])
    return x, moving_average(elev, int(round(window_m / grid_m)))


def grade_from_samples(distance_m: np.ndarray, elevation_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grade by position from an elevation given at each sample (standstill samples merged)."""
    d = np.asarray(distance_m, float)
    keep = np.concatenate([[True], np.diff(d) > 1e-6])
    x, h = d[keep], np.asarray(elevation_m, float)[keep]
    if x.size < 2:
        return np.array([0.0, 1.0]), np.zeros(2)
    g = np.diff(h) / np.diff(x)
    xm = 0.5 * (x[1:] + x[:-1])
    return np.concatenate([[0.0], xm, [x[-1]]]), np.concatenate([[g[0]], g, [g[-1]]])


# ---------------------------------------------------------------------------------------------------------
# column checks and the Cycle every format builds
# ---------------------------------------------------------------------------------------------------------

def numeric(frame, rows: Rows, column: str, allow_nan: bool) -> np.ndarray:
    import pandas as pd

    raw = frame[column]
    num = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    text = raw.astype(str).str.strip().str.lower()
    nan_text = text.isin(["nan", "", "none", "na"]).to_numpy()
    bad = np.flatnonzero(~np.isfinite(num) & (~nan_text | (not allow_nan)))
    if bad.size:
        i = int(bad[0])
        more = f" ({bad.size} bad rows in all)" if bad.size > 1 else ""
        raise rows.err(column, i, f"value {str(raw.iloc[i])!r} is not a finite number{more}")
    return num


def check_speed(rows: Rows, column: str, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    neg = np.flatnonzero(v < -NEGATIVE_SPEED_NOISE_MPS)
    if neg.size:
        i = int(neg[0])
        raise rows.err(column, i, f"value {v[i]:g} m/s is negative beyond the {NEGATIVE_SPEED_NOISE_MPS:g} m/s "
                                  f"of sensor noise")
    return np.maximum(v, 0.0)


def check_accel(rows: Rows, column: str, t: np.ndarray, v: np.ndarray, resampled: bool) -> None:
    acc = np.diff(v) / np.diff(t)
    bad = np.flatnonzero(np.abs(acc) > MAX_ACCEL_MPS2)
    if bad.size:
        i = int(bad[0]) + 1
        where = f"{'resampled ' if resampled else ''}sample {i + 1} (t = {t[i]:g} s)"
        raise CycleError(f"mission file {rows.path}, column '{column}': {where}: speed {v[i]:g} m/s after "
                         f"{v[i - 1]:g} over {t[i] - t[i - 1]:g} s is {abs(acc[i - 1]):.2f} m/s2, beyond the "
                         f"{MAX_ACCEL_MPS2:g} m/s2 no bus can make; smooth the measured trace with "
                         f"--resample-s (interval means, e.g. 1) or --speed-smoothing-s (moving average, e.g. 3)")


def build_mission(name: str, source: str, rows: Rows, speed_col: str, t: np.ndarray, v: np.ndarray,
                   altitude: np.ndarray, channels: dict[str, np.ndarray], options: MissionOptions,
                   meta: dict[str, Any], elevation_ready: bool = False) -> Cycle:
    """Resample, smooth, check, and build the Cycle (shared by both formats). ``elevation_ready``: the
    altitude is already the smoothed elevation at each sample (a mission file), used as it is."""
    t = t - t[0]
    steps = {"passengers", "door_open", "grid_available"}
    resampled = options.resample_s is not None
    if resampled:
        dt = float(options.resample_s)
        grid = dt * np.arange(int(np.floor(t[-1] / dt + 1e-9)) + 1)
        v = bin_means(t, v, grid, dt)
        altitude = np.interp(grid, t, altitude)
        channels = {k: (x[np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)] if k in steps
                        else bin_means(t, x, grid, dt)) for k, x in channels.items()}
        t = grid
    if options.speed_smoothing_s > 0:
        step = float(np.median(np.diff(t)))
        v = moving_average(v, int(round(options.speed_smoothing_s / step)))
    check_accel(rows, speed_col, t, v, resampled)
    dist = cumulative_distance_m(t, v)
    if elevation_ready:
        elevation = altitude
    else:
        x, elev = elevation_profile(dist, altitude, options.elevation_window_m)
        elevation = np.interp(dist, x, elev)
    gx, grade = grade_from_samples(dist, elevation)
    door = channels.get("door_open")
    stop = None
    if door is not None:
        opened = np.concatenate([[door[0] > 0.5], (door[1:] > 0.5) & (door[:-1] <= 0.5)])
        stop = opened & (v < 0.5)
    meta = dict(meta, mission_options=dataclasses.asdict(options), elevation_start_m=float(elevation[0]),
                n_samples=int(t.size))
    return Cycle(name=name, time_s=t, speed_mps=v, grade_distance_m=gx, grade=grade, stop=stop, source=source,
                 synthesized=False, meta=meta, channels={**channels, "elevation_m": elevation})
