"""Blocks of a network: a vehicle's trips in order, from the feed's block_id, a planner's CSV, or formed.

The forming rule (``BlockRule``), for the trips without a block, in order of departure:

1. a trip is taken by the vehicle that became free earliest at the stop where the trip starts (the same
   stop_id, or a stop within ``terminus_radius_m``), provided it arrived at least ``min_layover_s`` before;
2. else by the vehicle free earliest at another terminus within ``max_deadhead_m`` (straight line), when it
   arrived early enough for the deadhead (``deadhead_detour`` x that distance at ``deadhead_speed_kmh``)
   plus the minimum layover;
3. else a new vehicle takes it.

The deadhead's distance and time are kept (``deadhead_m``, ``deadhead_s``); the network sweep drives it
(``missions.deadhead_mission``, ``sweep``). Given blocks (the feed's ``block_id``, a planner's CSV) name the
trips but not how the bus gets between them: where a trip ends at another terminus than the next one starts
(farther than ``terminus_radius_m``), the deadhead is estimated by the same rule (``deadhead_detour`` x the
straight line at ``deadhead_speed_kmh``), however far (the planner chose it; ``max_deadhead_m`` only limits
forming). One that takes longer than the scheduled gap makes the next trip start late in the sweep.
A planner's ``blocks.csv`` (``block_id, trip_id``, in order) replaces the feed's and the formed blocks.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from pathlib import Path

import numpy as np
import pandas as pd

from .tables import NetworkError

EARTH_RADIUS_M = 6_371_000.0


@dataclasses.dataclass(frozen=True)
class BlockRule:
    min_layover_s: float = 300.0        # assumption: 5 min turnaround (driver break, timetable recovery)
    terminus_radius_m: float = 50.0     # assumption: stops this close are one terminus
    max_deadhead_m: float = 0.0         # 0: no deadheads; a vehicle only continues where it stands
    deadhead_speed_kmh: float = 20.0    # assumption: urban empty running
    deadhead_detour: float = 1.3        # assumption: road distance / straight line

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise NetworkError(f"block rule '{f.name}' = {v!r}: expected a number >= 0")
        if self.deadhead_speed_kmh <= 0:
            raise NetworkError(f"block rule 'deadhead_speed_kmh' = {self.deadhead_speed_kmh!r}: expected > 0")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def deadhead_estimate(dist_m: float, rule: BlockRule) -> tuple[float, float]:
    """(distance m, time s) of a deadhead between termini ``dist_m`` apart (straight line): 0 within one terminus
    (``terminus_radius_m``), else ``deadhead_detour`` x the line at ``deadhead_speed_kmh``."""
    if dist_m <= rule.terminus_radius_m:
        return 0.0, 0.0
    dead_m = dist_m * rule.deadhead_detour
    return dead_m, dead_m / (rule.deadhead_speed_kmh / 3.6)


def _haversine(lat1, lon1, lat2, lon2) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(math.sqrt(min(a, 1.0)))


def form_blocks(trips: pd.DataFrame, stops: pd.DataFrame, rule: BlockRule, prefix: str = "formed-") -> pd.DataFrame:
    """Blocks for ``trips`` by the rule of the module docstring (columns of ``blocks.parquet``)."""
    pos = {s: (la, lo) for s, la, lo in zip(stops["stop_id"], stops["lat"], stops["lon"])}
    order = trips.sort_values(["start_s", "trip_id"])
    vehicles: list[dict] = []   # each: last stop, free at (s), its trips
    rows = []
    for tid, first, last, t0, t1 in zip(order["trip_id"], order["first_stop_id"], order["last_stop_id"],
                                        order["start_s"], order["end_s"]):
        best, best_key = None, None
        for k, v in enumerate(vehicles):
            dist = 0.0 if v["stop"] == first else _haversine(*pos[v["stop"]], *pos[first])
            if dist > max(rule.terminus_radius_m, rule.max_deadhead_m):
                continue
            dead_m, dead_s = deadhead_estimate(dist, rule)
            tier = int(dead_m > 0)
            if v["free"] + dead_s + rule.min_layover_s > t0 + 1e-9:
                continue
            key = (tier, v["free"], k)
            if best_key is None or key < best_key:
                best, best_key = (k, dead_m, dead_s), key
        if best is None:
            vehicles.append({"stop": last, "free": t1, "n": 1})
            k, dead_m, dead_s = len(vehicles) - 1, 0.0, 0.0
            position = 0
        else:
            k, dead_m, dead_s = best
            v = vehicles[k]
            position = v["n"]
            v.update(stop=last, free=t1, n=v["n"] + 1)
        rows.append((f"{prefix}{k + 1:04d}", position, tid, "formed", dead_m, dead_s))
    return pd.DataFrame(rows, columns=["block_id", "position", "trip_id", "source", "deadhead_m", "deadhead_s"])


def read_blocks_csv(path: str | Path, trips: pd.DataFrame, stops: pd.DataFrame | None = None,
                    rule: BlockRule | None = None) -> pd.DataFrame:
    """A planner's blocks: ``block_id, trip_id`` rows in order; every trip of the day at most once."""
    p = Path(path)
    if not p.is_file():
        raise NetworkError(f"{p}: no such blocks file")
    df = pd.read_csv(p, dtype=str)
    for c in ("block_id", "trip_id"):
        if c not in df.columns:
            raise NetworkError(f"{p}: column '{c}' is missing (expected: block_id, trip_id)")
    known = set(trips["trip_id"])
    seen = set()
    for i, (b, t) in enumerate(zip(df["block_id"], df["trip_id"])):
        if pd.isna(b) or not str(b).strip():
            raise NetworkError(f"{p} line {i + 2}: field 'block_id': value {b!r}: expected a block id")
        if t not in known:
            raise NetworkError(f"{p} line {i + 2}: field 'trip_id': value {t!r}: not a trip of the network's day")
        if t in seen:
            raise NetworkError(f"{p} line {i + 2}: field 'trip_id': value {t!r}: in a block twice")
        seen.add(t)
    df["position"] = df.groupby("block_id", sort=False).cumcount()
    return _with_deadheads(df[["block_id", "position", "trip_id"]].assign(source="csv"), trips, p, stops, rule)


def _with_deadheads(blocks: pd.DataFrame, trips: pd.DataFrame, origin, stops: pd.DataFrame | None = None,
                    rule: BlockRule | None = None) -> pd.DataFrame:
    """Given blocks: check the trips of each follow in time; a deadhead between different termini is estimated
    by ``rule`` (``deadhead_estimate``) from the stops' positions (without ``stops``: 0 m, not driven)."""
    t = trips.set_index("trip_id")
    rule = rule or BlockRule()
    pos = {} if stops is None else {s: (la, lo) for s, la, lo in zip(stops["stop_id"], stops["lat"], stops["lon"])}
    dead = {}
    for b, g in blocks.groupby("block_id", sort=False):
        ids = g.sort_values("position")["trip_id"].tolist()
        for a, c in zip(ids, ids[1:]):
            if t.at[c, "start_s"] < t.at[a, "end_s"]:
                raise NetworkError(f"{origin}: block {b!r}: trip {c!r} departs ({t.at[c, 'start_s']:.0f} s) before "
                                   f"trip {a!r} arrives ({t.at[a, 'end_s']:.0f} s)")
            end, start = t.at[a, "last_stop_id"], t.at[c, "first_stop_id"]
            if end != start and end in pos and start in pos:
                dead[c] = deadhead_estimate(_haversine(*pos[end], *pos[start]), rule)
    return blocks.assign(deadhead_m=[dead.get(c, (0.0, 0.0))[0] for c in blocks["trip_id"]],
                         deadhead_s=[dead.get(c, (0.0, 0.0))[1] for c in blocks["trip_id"]])


def make_blocks(trips: pd.DataFrame, stops: pd.DataFrame, rule: BlockRule,
                blocks_csv: str | Path | None = None) -> pd.DataFrame:
    """blocks.csv if given; else the feed's block_id where trips have one, the rest formed by ``rule``."""
    if blocks_csv is not None:
        return read_blocks_csv(blocks_csv, trips, stops, rule)
    given = trips[trips["block_id"].astype(str) != ""]
    parts = []
    if not given.empty:
        g = given.sort_values(["block_id", "start_s"])
        b = pd.DataFrame({"block_id": g["block_id"].astype(str).to_numpy(), "trip_id": g["trip_id"].to_numpy()})
        b["position"] = b.groupby("block_id", sort=False).cumcount()
        parts.append(_with_deadheads(b[["block_id", "position", "trip_id"]].assign(source="feed"), trips,
                                     "trips.txt block_id", stops, rule))
    rest = trips[trips["block_id"].astype(str) == ""]
    if not rest.empty:
        parts.append(form_blocks(rest, stops, rule))
    out = pd.concat(parts, ignore_index=True)
    out["deadhead_m"] = out["deadhead_m"].astype(float)
    out["deadhead_s"] = out["deadhead_s"].astype(float)
    return out


def late_deadheads(blocks: pd.DataFrame, trips: pd.DataFrame) -> int:
    """How many deadheads take longer than the gap between the trip before and the one they lead to."""
    t = trips.set_index("trip_id")
    late = 0
    for _, g in blocks.groupby("block_id", sort=False):
        g = g.sort_values("position")
        ids, dead_s = g["trip_id"].tolist(), g["deadhead_s"].tolist()
        late += sum(dead_s[k] > t.at[ids[k], "start_s"] - t.at[ids[k - 1], "end_s"] for k in range(1, len(ids)))
    return int(late)


def block_sources(blocks: pd.DataFrame) -> dict:
    return {str(k): int(v) for k, v in blocks.groupby("source")["block_id"].nunique().items()}


def parse_depot(text: str, stops: pd.DataFrame) -> tuple[float, float]:
    """``--depot``: ``LAT,LON`` (degrees) or a stop_id of the network (its position)."""
    s = str(text).strip()
    known = dict(zip(stops["stop_id"].astype(str), zip(stops["lat"], stops["lon"])))
    if s in known:
        return float(known[s][0]), float(known[s][1])
    parts = s.split(",")
    try:
        lat, lon = (float(x) for x in parts)
    except ValueError:
        raise NetworkError(f"--depot {text!r}: expected LAT,LON in degrees or a stop_id of the network") from None
    return check_depot((lat, lon), f"--depot {text!r}")


def check_depot(depot, what: str = "depot") -> tuple[float, float]:
    """``depot`` as (lat, lon) in degrees; anything else: one NetworkError naming ``what`` and the value."""
    try:
        lat, lon = (float(x) for x in depot)
    except (TypeError, ValueError):
        raise NetworkError(f"{what} {depot!r}: expected (lat, lon) in degrees") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise NetworkError(f"{what}: ({lat!r}, {lon!r}): expected a latitude in -90..90 and a longitude in "
                           "-180..180 degrees")
    return lat, lon


def depot_legs(trips: pd.DataFrame, stops: pd.DataFrame, trip_ids, depot, rule: BlockRule
               ) -> tuple[tuple[float, float], tuple[float, float]]:
    """((distance m, time s) of the pull-out from ``depot`` to the first trip's first stop, the same of the
    pull-in from the last trip's last stop to the depot), each the block rule's estimate
    (``deadhead_estimate``: 0 within ``terminus_radius_m``, not driven); no depot (None): neither."""
    if depot is None:
        return (0.0, 0.0), (0.0, 0.0)
    pos = dict(zip(stops["stop_id"].astype(str), zip(stops["lat"], stops["lon"])))
    t = trips.set_index("trip_id")
    lat, lon = check_depot(depot)
    first, last = str(t.at[trip_ids[0], "first_stop_id"]), str(t.at[trip_ids[-1], "last_stop_id"])
    return (deadhead_estimate(_haversine(lat, lon, *pos[first]), rule),
            deadhead_estimate(_haversine(*pos[last], lat, lon), rule))


def drives_deadhead(deadhead_m, k: int) -> bool:
    """Whether a block drives a deadhead before its trip ``k`` (``deadhead_m``: the block's per trip): a distance
    (0 m: the trips meet at one terminus), never before the first trip."""
    return k > 0 and float(deadhead_m[k]) > 0.0


#: The kinds of a block's legs, in trips.parquet (trip) and deadheads.parquet (the others).
LEG_KINDS = ("pull_out", "trip", "deadhead", "pull_in")


def block_legs(deadhead_m, pull_out_m: float = 0.0, pull_in_m: float = 0.0) -> list[tuple[str, int]]:
    """A block's legs in order, (kind, trip position): the pull-out from the depot (a distance > 0), each trip
    with the deadhead before it (``drives_deadhead``), the pull-in to the depot (position: the trips' count)."""
    n = len(deadhead_m)
    legs = [("pull_out", 0)] if pull_out_m > 0 else []
    for k in range(n):
        if drives_deadhead(deadhead_m, k):
            legs.append(("deadhead", k))
        legs.append(("trip", k))
    return legs + ([("pull_in", n)] if pull_in_m > 0 else [])


def block_rule(net) -> BlockRule:
    """The network's block rule (its import's, ``network.json``; the defaults for a folder without one)."""
    return BlockRule(**dict(net.meta.get("block_rule") or {}))
