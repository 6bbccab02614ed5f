"""The mission Parquet format (``missions import`` writes it, ``load_mission`` reads it): one row a sample,
columns ``MISSION_COLUMNS``, the name, source and metadata in the schema's ``ebus_mc`` entry."""

from __future__ import annotations

# Lazy imports: start-up time: pandas and pyarrow load only when a mission file is read or written

import json
from pathlib import Path

import numpy as np

from ..core import Cycle, CycleError, cumulative_distance_m
from ..writer import jsonable
from .conditioning import MissionOptions, Rows, build_mission, check_speed, numeric
from .ztbus import ZTBUS_OPTIONAL_COLUMNS

#: Columns of the mission Parquet file (``missions import``): one row a sample.
MISSION_COLUMNS = ("time_s", "speed_mps", "distance_m", "elevation_m", "passengers", "ambient_temperature_c",
                   "grid_available", "door_open", "measured_power_w", "stop")
#: Columns a mission Parquet file has when its source had them (``ZTBUS_OPTIONAL_COLUMNS``).
OPTIONAL_MISSION_COLUMNS = tuple(ZTBUS_OPTIONAL_COLUMNS.values())


def sniff(path: Path) -> bool:
    """A mission Parquet file, by its suffix."""
    return path.suffix.lower() in (".parquet", ".pq")


def read_mission_parquet(path: str | Path, options: MissionOptions | None = None) -> Cycle:
    """A mission written by ``save_mission`` (``missions import``)."""
    import pyarrow.parquet as pq

    path = Path(path)
    rows = Rows(path, None)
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
    t = numeric(frame, rows, "time_s", False)
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise rows.err("time_s", i, f"value {t[i]:g} does not increase (previous row {t[i - 1]:g})")
    v = check_speed(rows, "speed_mps", t, numeric(frame, rows, "speed_mps", False))
    channels = {k: numeric(frame, rows, k, False) for k in ("passengers", "ambient_temperature_c",
                                                               "grid_available", "door_open", "measured_power_w")}
    channels.update({k: numeric(frame, rows, k, False) for k in OPTIONAL_MISSION_COLUMNS if k in frame.columns})
    elevation = numeric(frame, rows, "elevation_m", False)
    # the file's elevation is already smoothed by position: used as it is (resampling still applies)
    return build_mission(header.get("name", path.stem), header.get("source", str(path)), rows, "speed_mps", t, v,
                          elevation, channels, options or MissionOptions(), {**meta, "file": str(path)},
                          elevation_ready=True)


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
    header = {"name": cycle.name, "source": cycle.source, "meta": jsonable(cycle.meta)}
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"ebus_mc": json.dumps(header).encode()})
    pq.write_table(table, path)
    return path
