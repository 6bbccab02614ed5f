"""Schedule factors: what turns a timetable into a mission beyond the driving style (``MissionFactors``).

Declared here, below the noise specs and the networks, so that a spec's ``[schedule]`` table
(``noise.spec``) and the schedule missions (``networks.missions.schedule_mission``) check one set of fields
and ranges (``SCHEDULE_RANGES``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

from .factors import MissionFactorError
from ..._names import did_you_mean

#: field -> (lowest, highest, unit): the ranges a schedule factor must lie in (the ends included).
SCHEDULE_RANGES: dict[str, tuple[float, float, str]] = {
    "running_time_cv": (0.0, 1.0, "-"),
    "signal_stops_per_km": (0.0, 10.0, "1/km"),
    "signal_wait_s": (0.0, 600.0, "s"),
    "elevation_window_m": (0.0, 5000.0, "m"),
    "max_speed_kmh": (10.0, 120.0, "km/h"),
}


class ScheduleFactorError(MissionFactorError):
    """A schedule factor is unknown or out of its range (message names the field, the value and the range)."""


@dataclasses.dataclass(frozen=True)
class ScheduleFactors:
    """What turns a timetable into a mission beyond the driving style (``MissionFactors``)."""
    running_time_cv: float = 0.10       # assumption: stop-to-stop running times vary ~10 % with traffic
    signal_stops_per_km: float = 0.5    # assumption: stops at signals / in traffic between the bus stops
    signal_wait_s: float = 20.0         # assumption: mean wait at such a stop
    elevation_window_m: float = 200.0   # as measured missions (cycles.missions.MissionOptions)
    max_speed_kmh: float = 70.0         # assumption: the fastest a city bus is driven where a timetable needs it

    def validate(self) -> "ScheduleFactors":
        for f, (lo, hi, unit) in SCHEDULE_RANGES.items():
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo <= v <= hi):
                raise ScheduleFactorError(f"schedule factor '{f}' = {v!r}: expected {lo:g} to {hi:g} {unit}")
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def schedule_from_mapping(values: Mapping[str, Any], base: ScheduleFactors | None = None) -> ScheduleFactors:
    """``base`` (the defaults) with ``values`` (field -> number) replacing its fields, validated: an unknown
    field, a value that is not a number or one out of its range raises ``ScheduleFactorError`` naming it."""
    out: dict[str, float] = {}
    for key, value in values.items():
        if key not in SCHEDULE_RANGES:
            raise ScheduleFactorError(f"unknown schedule factor '{key}' = {value!r}{did_you_mean(key, SCHEDULE_RANGES)}"
                                      f"; expected one of {', '.join(SCHEDULE_RANGES)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScheduleFactorError(f"schedule factor '{key}' = {value!r}: must be a number")
        out[key] = float(value)
    return dataclasses.replace(base or ScheduleFactors(), **out).validate()
