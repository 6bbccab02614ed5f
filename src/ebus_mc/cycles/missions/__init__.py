"""Measured missions: a real bus's logged trip read into a ``Cycle`` that carries its measured channels.

A mission is a drive cycle (the driven speed, the road by position) plus per-sample channels
(``core.CHANNELS``): passengers on board, ambient temperature, grid availability, door openings and the
vehicle's measured electric power, kept as a reference the simulation is compared against.

Formats (``FORMATS``: one row a logger format, each in its own module)
    ``ztbus``: one mission file of the ZTBus dataset (Widmer, Ritter, Onder, "ZTBus: A Large Dataset of
    Time-Resolved City Bus Driving Missions", Scientific Data 10:687, 2023, doi:10.1038/s41597-023-02600-6;
    CC-BY-4.0). Columns used: ``time_unix`` (s), ``odometry_vehicleSpeed`` (m/s), ``gnss_altitude`` (m, NaN
    where GNSS was lost), ``temperature_ambient`` (K), ``itcs_numberOfPassengers`` (given at stop events,
    NaN between), ``status_doorIsOpen``, ``status_gridIsAvailable`` (0/1), ``electric_powerDemand`` (W).
    ``ebus-mc``: the Parquet file (``parquet``) ``missions import`` writes (columns ``MISSION_COLUMNS``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, NamedTuple

from ..core import Cycle, CycleError
from ..stats import mission_summary, route_statistics
from . import parquet, ztbus
from .conditioning import MissionOptions, elevation_profile, moving_average, pass_mean_altitude
from .parquet import MISSION_COLUMNS, mission_frame, read_mission_parquet, save_mission
from .ztbus import ZTBUS_CITATION, ZTBUS_COLUMNS, metadata_energy_per_km, metadata_quantiles, read_ztbus


class Format(NamedTuple):
    """A mission format: its reader ``read(path, options)`` and ``sniff(path)``, true for a file of the format."""

    read: Callable[..., Cycle]
    sniff: Callable[[Path], bool]


#: The mission formats by name, in the order ``detect_format`` tries them; a new logger: a module and a row.
REGISTRY = {"ztbus": Format(read_ztbus, ztbus.sniff), "ebus-mc": Format(read_mission_parquet, parquet.sniff)}
FORMATS = tuple(REGISTRY)


def detect_format(path: str | Path) -> str:
    path = Path(path)
    for name, fmt in REGISTRY.items():
        if fmt.sniff(path):
            return name
    raise CycleError(f"mission file {path}: format not recognised (expected a ZTBus CSV or a mission Parquet "
                     f"file from 'ebus-mc missions import'); give --format one of {', '.join(FORMATS)}")


def load_mission(path: str | Path, fmt: str | None = None, options: MissionOptions | None = None) -> Cycle:
    """A measured mission (``fmt``: ``ztbus``, ``ebus-mc``; default: detected from the file)."""
    fmt = fmt or detect_format(path)
    if fmt not in REGISTRY:
        raise CycleError(f"mission file {path}: unknown format {fmt!r}; expected one of {', '.join(FORMATS)}")
    return REGISTRY[fmt].read(path, options)


__all__ = ["MissionOptions", "load_mission", "read_ztbus", "read_mission_parquet", "save_mission",
           "mission_frame", "mission_summary", "detect_format", "elevation_profile", "pass_mean_altitude",
           "moving_average", "FORMATS", "REGISTRY", "MISSION_COLUMNS", "ZTBUS_COLUMNS", "ZTBUS_CITATION",
           "route_statistics", "metadata_quantiles", "metadata_energy_per_km"]
