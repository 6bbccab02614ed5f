"""Measured missions: a real bus's logged trip read into a ``Cycle`` that carries its measured channels.

A mission is a drive cycle (the driven speed, the road by position) plus per-sample channels
(``core.CHANNELS``): passengers on board, ambient temperature, grid availability, door openings and the
vehicle's measured electric power, kept as a reference the simulation is compared against.

Formats
    ``ztbus``: one mission file of the ZTBus dataset (Widmer, Ritter, Onder, "ZTBus: A Large Dataset of
    Time-Resolved City Bus Driving Missions", Scientific Data 10:687, 2023, doi:10.1038/s41597-023-02600-6;
    CC-BY-4.0). Columns used: ``time_unix`` (s), ``odometry_vehicleSpeed`` (m/s), ``gnss_altitude`` (m, NaN
    where GNSS was lost), ``temperature_ambient`` (K), ``itcs_numberOfPassengers`` (given at stop events,
    NaN between), ``status_doorIsOpen``, ``status_gridIsAvailable`` (0/1), ``electric_powerDemand`` (W).
    ``ebus-mc``: the Parquet file ``missions import`` writes (columns ``MISSION_COLUMNS``).

How the ZTBus channels become model inputs (``MissionOptions``)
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

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .core import Cycle, CycleError, cumulative_distance_m

FORMATS = ("ztbus", "ebus-mc")
KELVIN = 273.15
NEGATIVE_SPEED_NOISE_MPS = 0.5
ELEVATION_GRID_M = 5.0

ZTBUS_COLUMNS = {
    "time_unix": "time (s)",
    "odometry_vehicleSpeed": "speed (m/s)",
    "gnss_altitude": "GNSS altitude (m)",
    "temperature_ambient": "ambient temperature (K)",
    "itcs_numberOfPassengers": "passengers at stop events",
    "status_doorIsOpen": "door open (0/1)",
    "status_gridIsAvailable": "grid available (0/1)",
    "electric_powerDemand": "measured electric power demand (W)",
}

#: Columns a ZTBus mission file may have that are kept as reference channels when present (never model inputs):
#: the road-load regression (``ebus_mc.roadload``) reads them.
ZTBUS_OPTIONAL_COLUMNS = {
    "traction_tractionForce": "measured_traction_force_n",
    "traction_brakePressure": "measured_brake_pressure_pa",
}

#: Columns of the mission Parquet file (``missions import``): one row a sample.
MISSION_COLUMNS = ("time_s", "speed_mps", "distance_m", "elevation_m", "passengers", "ambient_temperature_c",
                   "grid_available", "door_open", "measured_power_w", "stop")
#: Columns a mission Parquet file has when its source had them (``ZTBUS_OPTIONAL_COLUMNS``).
OPTIONAL_MISSION_COLUMNS = tuple(ZTBUS_OPTIONAL_COLUMNS.values())

ZTBUS_CITATION = ("ZTBus: Widmer, Ritter, Onder, Scientific Data 10:687 (2023), doi:10.1038/s41597-023-02600-6, "
                  "CC-BY-4.0")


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


class _Rows:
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

def _fill_linear(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    if not ok.any():
        return x
    return np.interp(t, t[ok], x[ok])


def _fill_hold(x: np.ndarray, first: float = 0.0) -> np.ndarray:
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


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples (odd), the window shrinking at the ends."""
    if n <= 1 or x.size < 2:
        return x.copy()
    n = n + 1 - n % 2
    half = n // 2
    c = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(x.size)
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def _bin_means(t: np.ndarray, x: np.ndarray, grid: np.ndarray, dt: float) -> np.ndarray:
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
    return x, _moving_average(elev, int(round(window_m / grid_m)))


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
# readers
# ---------------------------------------------------------------------------------------------------------

def _numeric(frame, rows: _Rows, column: str, allow_nan: bool) -> np.ndarray:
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


def _check_speed(rows: _Rows, column: str, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    neg = np.flatnonzero(v < -NEGATIVE_SPEED_NOISE_MPS)
    if neg.size:
        i = int(neg[0])
        raise rows.err(column, i, f"value {v[i]:g} m/s is negative beyond the {NEGATIVE_SPEED_NOISE_MPS:g} m/s "
                                  f"of sensor noise")
    return np.maximum(v, 0.0)


def _check_accel(rows: _Rows, column: str, t: np.ndarray, v: np.ndarray, resampled: bool) -> None:
    from .io import MAX_ACCEL_MPS2

    acc = np.diff(v) / np.diff(t)
    bad = np.flatnonzero(np.abs(acc) > MAX_ACCEL_MPS2)
    if bad.size:
        i = int(bad[0]) + 1
        where = f"{'resampled ' if resampled else ''}sample {i + 1} (t = {t[i]:g} s)"
        raise CycleError(f"mission file {rows.path}, column '{column}': {where}: speed {v[i]:g} m/s after "
                         f"{v[i - 1]:g} over {t[i] - t[i - 1]:g} s is {abs(acc[i - 1]):.2f} m/s2, beyond the "
                         f"{MAX_ACCEL_MPS2:g} m/s2 no bus can make; smooth the measured trace with "
                         f"--resample-s (interval means, e.g. 1) or --speed-smoothing-s (moving average, e.g. 3)")


def _build_mission(name: str, source: str, rows: _Rows, speed_col: str, t: np.ndarray, v: np.ndarray,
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
        v = _bin_means(t, v, grid, dt)
        altitude = np.interp(grid, t, altitude)
        channels = {k: (x[np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 1)] if k in steps
                        else _bin_means(t, x, grid, dt)) for k, x in channels.items()}
        t = grid
    if options.speed_smoothing_s > 0:
        step = float(np.median(np.diff(t)))
        v = _moving_average(v, int(round(options.speed_smoothing_s / step)))
    _check_accel(rows, speed_col, t, v, resampled)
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


def read_ztbus(path: str | Path, options: MissionOptions | None = None) -> Cycle:
    """One ZTBus mission CSV as a Cycle with measured channels (module docstring)."""
    import pandas as pd

    options = options or MissionOptions()
    path = Path(path)
    rows = _Rows(path, 2)
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    except FileNotFoundError:
        raise CycleError(f"mission file {path}: not found") from None
    except Exception as e:
        raise CycleError(f"mission file {path}: cannot be read as CSV: {e}") from None
    missing = [c for c in ZTBUS_COLUMNS if c not in frame.columns]
    if missing:
        raise rows.err(missing[0], None, f"missing column ({ZTBUS_COLUMNS[missing[0]]}); a ZTBus mission file has "
                                         f"{', '.join(ZTBUS_COLUMNS)}")
    if len(frame) < 2:
        raise rows.err(None, None, "needs at least 2 rows")
    t = _numeric(frame, rows, "time_unix", allow_nan=False)
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise rows.err("time_unix", i, f"value {t[i]:.0f} does not increase (previous row {t[i - 1]:.0f}); time "
                                       f"must increase strictly")
    v = _check_speed(rows, "odometry_vehicleSpeed", t, _numeric(frame, rows, "odometry_vehicleSpeed", False))
    altitude = _numeric(frame, rows, "gnss_altitude", allow_nan=True)
    if not np.isfinite(altitude).any():
        raise rows.err("gnss_altitude", None, "has no finite value (no elevation can be derived)")
    n_alt_gaps = int((~np.isfinite(altitude)).sum())
    if options.elevation_cell_m > 0:
        for col in ("gnss_latitude", "gnss_longitude"):
            if col not in frame.columns:
                raise rows.err(col, None, f"missing column (GNSS position in radians), needed by the option "
                                          f"elevation_cell_m = {options.elevation_cell_m:g} m (--elevation-cell-m)")
        altitude = pass_mean_altitude(_numeric(frame, rows, "gnss_latitude", allow_nan=True),
                                      _numeric(frame, rows, "gnss_longitude", allow_nan=True), altitude,
                                      options.elevation_cell_m)
    altitude = _fill_linear(t, altitude)
    temp_k = _numeric(frame, rows, "temperature_ambient", allow_nan=True)
    bad = np.flatnonzero(np.isfinite(temp_k) & ((temp_k < 200.0) | (temp_k > 340.0)))
    if bad.size:
        i = int(bad[0])
        raise rows.err("temperature_ambient", i, f"value {temp_k[i]:g} K is not an ambient temperature in kelvin")
    power = _numeric(frame, rows, "electric_powerDemand", allow_nan=True)
    n_power_gaps = int((~np.isfinite(power)).sum())
    pax = _numeric(frame, rows, "itcs_numberOfPassengers", allow_nan=True)
    neg = np.flatnonzero(pax < 0)
    if neg.size:
        raise rows.err("itcs_numberOfPassengers", int(neg[0]), f"value {pax[neg[0]]:g} is negative")
    flags = {}
    for col, key in (("status_doorIsOpen", "door_open"), ("status_gridIsAvailable", "grid_available")):
        x = _numeric(frame, rows, col, allow_nan=True)
        bad = np.flatnonzero(np.isfinite(x) & (x != 0) & (x != 1))
        if bad.size:
            raise rows.err(col, int(bad[0]), f"value {x[bad[0]]:g} is not 0 or 1")
        flags[key] = _fill_hold(x)
    channels = {
        "passengers": _fill_hold(pax),
        "ambient_temperature_c": _fill_linear(t, temp_k) - KELVIN if np.isfinite(temp_k).any()
        else np.full_like(t, np.nan),
        "grid_available": flags["grid_available"],
        "door_open": flags["door_open"],
        "measured_power_w": _fill_linear(t, power),
    }
    for col, key in ZTBUS_OPTIONAL_COLUMNS.items():
        if col in frame.columns:
            x = _numeric(frame, rows, col, allow_nan=True)
            if np.isfinite(x).any():
                channels[key] = _fill_linear(t, x)
    meta = {"format": "ztbus", "citation": ZTBUS_CITATION, "file": str(path), "time_unix_start": float(t[0]),
            "gnss_altitude_gaps": n_alt_gaps, "measured_power_gaps": n_power_gaps,
            "passenger_events": int(np.isfinite(pax).sum())}
    return _build_mission(path.stem, str(path), rows, "odometry_vehicleSpeed", t, v, altitude, channels, options,
                          meta)


def read_mission_parquet(path: str | Path, options: MissionOptions | None = None) -> Cycle:
    """A mission written by ``save_mission`` (``missions import``)."""
    import pyarrow.parquet as pq

    path = Path(path)
    rows = _Rows(path, None)
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise CycleError(f"mission file {path}: not found") from None
    except Exception as e:
        raise CycleError(f"mission file {path}: cannot be read as Parquet: {e}") from None
    frame = table.to_pandas()
    missing = [c for c in MISSION_COLUMNS if c not in frame.columns]
    if missing:
        raise rows.err(missing[0], None, f"missing column; a mission file has {', '.join(MISSION_COLUMNS)}")
    header = json.loads((table.schema.metadata or {}).get(b"ebus_mc", b"{}"))
    meta = dict(header.get("meta", {}))
    t = _numeric(frame, rows, "time_s", False)
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise rows.err("time_s", i, f"value {t[i]:g} does not increase (previous row {t[i - 1]:g})")
    v = _check_speed(rows, "speed_mps", t, _numeric(frame, rows, "speed_mps", False))
    channels = {k: _numeric(frame, rows, k, False) for k in ("passengers", "ambient_temperature_c",
                                                               "grid_available", "door_open", "measured_power_w")}
    channels.update({k: _numeric(frame, rows, k, False) for k in OPTIONAL_MISSION_COLUMNS if k in frame.columns})
    elevation = _numeric(frame, rows, "elevation_m", False)
    # the file's elevation is already smoothed by position: used as it is (resampling still applies)
    return _build_mission(header.get("name", path.stem), header.get("source", str(path)), rows, "speed_mps", t, v,
                          elevation, channels, options or MissionOptions(), {**meta, "file": str(path)},
                          elevation_ready=True)


def detect_format(path: str | Path) -> str:
    path = Path(path)
    if path.suffix.lower() in (".parquet", ".pq"):
        return "ebus-mc"
    if path.suffix.lower() == ".csv":
        try:
            with open(path, encoding="utf-8") as fh:
                header = fh.readline()
        except (FileNotFoundError, UnicodeDecodeError) as e:
            raise CycleError(f"mission file {path}: cannot be read ({e})") from None
        if "electric_powerDemand" in header or "odometry_vehicleSpeed" in header:
            return "ztbus"
    raise CycleError(f"mission file {path}: format not recognised (expected a ZTBus CSV or a mission Parquet "
                     f"file from 'ebus-mc missions import'); give --format one of {', '.join(FORMATS)}")


def load_mission(path: str | Path, fmt: str | None = None, options: MissionOptions | None = None) -> Cycle:
    """A measured mission (``fmt``: ``ztbus``, ``ebus-mc``; default: detected from the file)."""
    fmt = fmt or detect_format(path)
    if fmt == "ztbus":
        return read_ztbus(path, options)
    if fmt == "ebus-mc":
        return read_mission_parquet(path, options)
    raise CycleError(f"mission file {path}: unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")


def mission_frame(cycle: Cycle):
    """The mission as one table (``MISSION_COLUMNS``), one row a sample."""
    import pandas as pd

    if cycle.channels is None:
        raise CycleError(f"cycle {cycle.name!r} has no measured channels (not a mission)")
    ch = cycle.channels
    optional = {k: ch[k] for k in OPTIONAL_MISSION_COLUMNS if k in ch}
    return pd.DataFrame({
        "time_s": cycle.time_s, "speed_mps": cycle.speed_mps,
        "distance_m": cumulative_distance_m(cycle.time_s, cycle.speed_mps), "elevation_m": ch["elevation_m"],
        "passengers": ch["passengers"], "ambient_temperature_c": ch["ambient_temperature_c"],
        "grid_available": ch["grid_available"], "door_open": ch["door_open"],
        "measured_power_w": ch["measured_power_w"],
        "stop": np.zeros(cycle.time_s.size, bool) if cycle.stop is None else cycle.stop,
        **optional,
    })


def save_mission(cycle: Cycle, path: str | Path) -> Path:
    """Write a mission as Parquet (read back by ``load_mission``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pandas(mission_frame(cycle), preserve_index=False)
    from .io import _jsonable

    header = {"name": cycle.name, "source": cycle.source, "meta": _jsonable(cycle.meta)}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"ebus_mc": json.dumps(header).encode()})
    pq.write_table(table, path)
    return path


def mission_summary(cycle: Cycle) -> dict[str, float]:
    """Measured figures of a mission: distance, duration and the measured electric energy (trapezoidal)."""
    ch = cycle.channels or {}
    t = cycle.time_s
    dist_km = cycle.distance_m / 1000.0
    out = {"distance_km": dist_km, "duration_s": cycle.duration_s}
    if "measured_power_w" in ch:
        p = ch["measured_power_w"]
        pos, neg = np.maximum(p, 0.0), np.minimum(p, 0.0)
        j = lambda x: float(np.trapezoid(x, t)) / 3.6e6
        out.update(measured_energy_kwh=j(p), measured_positive_kwh=j(pos), measured_recuperated_kwh=-j(neg),
                   measured_kwh_per_km=j(p) / max(dist_km, 1e-9))
    for key in ("passengers", "ambient_temperature_c", "grid_available"):
        if key in ch:
            out[f"mean_{key}"] = float(np.mean(ch[key]))
    return out


__all__ = ["MissionOptions", "load_mission", "read_ztbus", "read_mission_parquet", "save_mission",
           "mission_frame", "mission_summary", "detect_format", "elevation_profile", "pass_mean_altitude", "FORMATS", "MISSION_COLUMNS",
           "ZTBUS_COLUMNS", "ZTBUS_CITATION", "route_statistics", "metadata_quantiles", "metadata_energy_per_km"]


# ---------------------------------------------------------------------------------------------------------
# statistics for mission specs (noise_specs/ztbus-zurich.toml says which numbers come from here)
# ---------------------------------------------------------------------------------------------------------

def route_statistics(cycle: Cycle, layover_s: float = 120.0) -> dict[str, float]:
    """Route and stop statistics of a measured mission: stops (a standstill, with or without a door opening,
    shorter than ``layover_s``) per km and their mean duration and spread, terminus layovers (longer
    standstills with the doors open) per km, speeds, the 1 s acceleration extremes and the climb per km."""
    t, v = cycle.time_s, cycle.speed_mps
    still = v < 0.3
    door = (cycle.channels or {}).get("door_open", np.zeros_like(v))
    runs, i = [], 0
    while i < v.size:
        if still[i]:
            j = i
            while j < v.size and still[j]:
                j += 1
            runs.append((float(t[min(j, v.size - 1)] - t[i]), bool(door[i:j].max() > 0.5)))
            i = j
        else:
            i += 1
    km = cycle.distance_m / 1000.0
    stops = np.array([d for d, _ in runs if d <= layover_s])
    layovers = np.array([d for d, o in runs if d > layover_s and o])
    a = np.diff(v) / np.diff(t)
    elev = (cycle.channels or {}).get("elevation_m")
    climb = float(np.sum(np.maximum(np.diff(elev), 0.0))) if elev is not None else 0.0
    moving = v > 0.3
    return {"distance_km": km, "stops_per_km": stops.size / km, "dwell_mean_s": float(stops.mean()),
            "dwell_cv": float(stops.std() / stops.mean()), "layover_s_per_km": float(layovers.sum()) / km,
            "layovers": int(layovers.size), "max_speed_kmh": float(3.6 * v.max()),
            "p95_moving_speed_kmh": float(3.6 * np.percentile(v[moving], 95)),
            "max_accel_mps2": float(a.max()), "max_decel_mps2": float(-a.min()), "climb_m_per_km": climb / km,
            "p95_abs_grade": float(np.percentile(np.abs(cycle.grade), 95))}


def metadata_quantiles(path: str | Path, column: str, n: int = 20, offset: float = 0.0) -> list[float]:
    """``n`` equally likely values of a column of a ZTBus metaData file (its quantiles at (k + 0.5) / n),
    plus ``offset`` (e.g. -273.15 for kelvin to Celsius): a discrete stand-in for its distribution."""
    import pandas as pd

    x = pd.to_numeric(pd.read_csv(path)[column], errors="coerce").dropna().to_numpy(float) + offset
    return [float(q) for q in np.quantile(x, (np.arange(n) + 0.5) / n)]


def metadata_energy_per_km(path: str | Path):
    """(energy per km in kWh/km, mission-mean ambient temperature in C) of every mission of a metaData file."""
    import pandas as pd

    d = pd.read_csv(path)
    return (d["energyConsumption"].to_numpy(float) / 3.6e6 / (d["drivenDistance"].to_numpy(float) / 1000.0),
            d["temperature_ambient_mean"].to_numpy(float) - KELVIN)
