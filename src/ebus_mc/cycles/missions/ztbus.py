"""The ZTBus logger format: one mission CSV of the ZTBus dataset (Widmer, Ritter, Onder, "ZTBus: A Large
Dataset of Time-Resolved City Bus Driving Missions", Scientific Data 10:687, 2023, doi:10.1038/s41597-023-02600-6;
CC-BY-4.0), and the dataset's metaData file (one row a mission).

Columns used: ``time_unix`` (s), ``odometry_vehicleSpeed`` (m/s), ``gnss_altitude`` (m, NaN where GNSS was
lost), ``temperature_ambient`` (K), ``itcs_numberOfPassengers`` (given at stop events, NaN between),
``status_doorIsOpen``, ``status_gridIsAvailable`` (0/1), ``electric_powerDemand`` (W). How they become model
inputs: ``conditioning``.
"""

from __future__ import annotations

# Lazy imports: start-up time: pandas loads only when a file is read

from pathlib import Path

import numpy as np

from ..core import Cycle, CycleError
from .conditioning import MissionOptions, Rows, build_mission, check_speed, fill_hold, fill_linear, numeric, pass_mean_altitude

KELVIN = 273.15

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

ZTBUS_CITATION = ("ZTBus: Widmer, Ritter, Onder, Scientific Data 10:687 (2023), doi:10.1038/s41597-023-02600-6, "
                  "CC-BY-4.0")


def sniff(path: Path) -> bool:
    """A ZTBus mission CSV: its first line names the ZTBus speed or power column."""
    if path.suffix.lower() != ".csv":
        return False
    try:
        with open(path, encoding="utf-8") as fh:
            header = fh.readline()
    except (FileNotFoundError, UnicodeDecodeError) as e:
        raise CycleError(f"mission file {path}: cannot be read ({e})") from None
    return "electric_powerDemand" in header or "odometry_vehicleSpeed" in header


def read_ztbus(path: str | Path, options: MissionOptions | None = None) -> Cycle:
    """One ZTBus mission CSV as a Cycle with measured channels (module docstring)."""
    import pandas as pd

    options = options or MissionOptions()
    path = Path(path)
    rows = Rows(path, 2)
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
    t = numeric(frame, rows, "time_unix", allow_nan=False)
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise rows.err("time_unix", i, f"value {t[i]:.0f} does not increase (previous row {t[i - 1]:.0f}); time "
                                       f"must increase strictly")
    v = check_speed(rows, "odometry_vehicleSpeed", t, numeric(frame, rows, "odometry_vehicleSpeed", False))
    altitude = numeric(frame, rows, "gnss_altitude", allow_nan=True)
    if not np.isfinite(altitude).any():
        raise rows.err("gnss_altitude", None, "has no finite value (no elevation can be derived)")
    n_alt_gaps = int((~np.isfinite(altitude)).sum())
    if options.elevation_cell_m > 0:
        for col in ("gnss_latitude", "gnss_longitude"):
            if col not in frame.columns:
                raise rows.err(col, None, f"missing column (GNSS position in radians), needed by the option "
                                          f"elevation_cell_m = {options.elevation_cell_m:g} m (--elevation-cell-m)")
        altitude = pass_mean_altitude(numeric(frame, rows, "gnss_latitude", allow_nan=True),
                                      numeric(frame, rows, "gnss_longitude", allow_nan=True), altitude,
                                      options.elevation_cell_m)
    altitude = fill_linear(t, altitude)
    temp_k = numeric(frame, rows, "temperature_ambient", allow_nan=True)
    bad = np.flatnonzero(np.isfinite(temp_k) & ((temp_k < 200.0) | (temp_k > 340.0)))
    if bad.size:
        i = int(bad[0])
        raise rows.err("temperature_ambient", i, f"value {temp_k[i]:g} K is not an ambient temperature in kelvin")
    power = numeric(frame, rows, "electric_powerDemand", allow_nan=True)
    n_power_gaps = int((~np.isfinite(power)).sum())
    pax = numeric(frame, rows, "itcs_numberOfPassengers", allow_nan=True)
    neg = np.flatnonzero(pax < 0)
    if neg.size:
        raise rows.err("itcs_numberOfPassengers", int(neg[0]), f"value {pax[neg[0]]:g} is negative")
    flags = {}
    for col, key in (("status_doorIsOpen", "door_open"), ("status_gridIsAvailable", "grid_available")):
        x = numeric(frame, rows, col, allow_nan=True)
        bad = np.flatnonzero(np.isfinite(x) & (x != 0) & (x != 1))
        if bad.size:
            raise rows.err(col, int(bad[0]), f"value {x[bad[0]]:g} is not 0 or 1")
        flags[key] = fill_hold(x)
    channels = {
        "passengers": fill_hold(pax),
        "ambient_temperature_c": fill_linear(t, temp_k) - KELVIN if np.isfinite(temp_k).any()
        else np.full_like(t, np.nan),
        "grid_available": flags["grid_available"],
        "door_open": flags["door_open"],
        "measured_power_w": fill_linear(t, power),
    }
    for col, key in ZTBUS_OPTIONAL_COLUMNS.items():
        if col in frame.columns:
            x = numeric(frame, rows, col, allow_nan=True)
            if np.isfinite(x).any():
                channels[key] = fill_linear(t, x)
    meta = {"format": "ztbus", "citation": ZTBUS_CITATION, "file": str(path), "time_unix_start": float(t[0]),
            "gnss_altitude_gaps": n_alt_gaps, "measured_power_gaps": n_power_gaps,
            "passenger_events": int(np.isfinite(pax).sum())}
    return build_mission(path.stem, str(path), rows, "odometry_vehicleSpeed", t, v, altitude, channels, options,
                          meta)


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
