"""GTFS feed -> ``Network``: one service day's trips with stop distances along their shapes and elevation.

Read with gtfs-kit (``gtfs_kit.read_feed``); this module only selects, checks and measures:

- the service day (``date``, YYYYMMDD; default the feed's first weekday with service) and the route types
  (``route_types``: "3,11,700-799"; default all);
- the distance of each stop along its trip's shape: ``shape_dist_traveled`` where stop_times and shapes both
  carry it (converted to metres: the unit is the one of m, km, mi, ft that makes the shapes' stated lengths
  closest to their measured ones), else each stop projected onto the shape (shapely, in the feed's UTM zone
  from pyproj), in order: a stop is looked for only after the previous one, so loops and out-and-back shapes
  keep their stops in sequence;
- every stop within ``max_stop_offset_m`` of its shape, times that never go backwards within a trip;
- elevation per shape (``elevation.py``): a CSV, a DEM raster, or none (flat, with a warning).

Every error is one line naming the file, the row (line of the file, header = line 1), the field and the value.
"""

from __future__ import annotations

# Lazy imports: start-up time (JAX, scipy, shapely, pyproj, rasterio and gtfs-kit load only when a feed is read, a mission made or a sweep run)

import math
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from .tables import Network, NetworkError

#: Columns the importer needs, per GTFS file.
REQUIRED = {
    "routes.txt": ("route_id", "route_type"),
    "trips.txt": ("route_id", "service_id", "trip_id", "shape_id"),
    "stop_times.txt": ("trip_id", "arrival_time", "departure_time", "stop_id", "stop_sequence"),
    "stops.txt": ("stop_id", "stop_lat", "stop_lon"),
    "shapes.txt": ("shape_id", "shape_pt_lat", "shape_pt_lon", "shape_pt_sequence"),
}
MAX_STOP_OFFSET_M = 150.0   # assumption: a stop farther from its shape than this is a feed error
UNIT_M = {"m": 1.0, "km": 1000.0, "mi": 1609.344, "ft": 0.3048}


def parse_route_types(text: str | None) -> set[int] | None:
    """'3,11,700-799' -> {3, 11, 700, ..., 799}; None or '' -> None (all)."""
    if text is None or not str(text).strip():
        return None
    out: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if lo > hi:
                    raise ValueError
                out.update(range(lo, hi + 1))
            else:
                out.add(int(part))
        except ValueError:
            raise NetworkError(f"--route-types: value {part!r}: expected integers or ranges, e.g. 3,11,700-799"
                               ) from None
    return out


def _seconds(value, file: str, line: int, field: str) -> float:
    try:
        h, m, s = (int(x) for x in str(value).strip().split(":"))
    except (ValueError, AttributeError):
        raise NetworkError(f"{file} line {line}: field '{field}': value {value!r}: expected HH:MM:SS") from None
    return float(h * 3600 + m * 60 + s)


def _utm(lat: float, lon: float):
    import pyproj

    zone = int(math.floor((lon + 180.0) / 6.0)) % 60 + 1
    epsg = (32600 if lat >= 0 else 32700) + zone
    return pyproj.Transformer.from_crs(4326, epsg, always_xy=True)


def read_feed(feed: str | Path):
    """The gtfs-kit Feed with the files and columns the importer needs (else one NetworkError line)."""
    import gtfs_kit as gk

    from ..registry import resolve

    path = resolve("network", feed, NetworkError)   # a path, or a name in EBUS_MC_NETWORKS_DIR / networks/
    try:
        f = gk.read_feed(path, dist_units="m")
    except Exception as e:  # gtfs-kit raises plain exceptions for unreadable archives
        raise NetworkError(f"{path}: not a readable GTFS feed ({type(e).__name__}: {e})") from None
    for file, cols in REQUIRED.items():
        table = getattr(f, file[:-4])
        if table is None:
            raise NetworkError(f"{path}: {file} is missing (required: {', '.join(REQUIRED)})")
        for c in cols:
            if c not in table.columns:
                raise NetworkError(f"{path}/{file}: column '{c}' is missing (required: {', '.join(cols)})")
    return f


def service_date(f, date: str | None, origin: str) -> str:
    dates = f.get_dates()
    if not dates:
        raise NetworkError(f"{origin}: calendar.txt / calendar_dates.txt give no service date")
    if date is None:
        import datetime as dt

        for d in dates:
            if dt.datetime.strptime(d, "%Y%m%d").weekday() < 5 and len(f.get_trips(d)) > 0:
                return d
        return dates[0]
    if str(date) not in dates:
        raise NetworkError(f"--date: value {date!r}: not a service date of {origin} ({dates[0]} to {dates[-1]})")
    return str(date)


def import_feed(feed: str | Path, *, date: str | None = None, route_types: str | set[int] | None = None,
                elevation_csv: str | Path | None = None, dem: str | Path | None = None,
                max_stop_offset_m: float = MAX_STOP_OFFSET_M, blocks_csv: str | Path | None = None,
                block_rule=None, log: Callable[[str], None] | None = None) -> Network:
    """Read a GTFS feed into a ``Network`` for one service day (see the module docstring)."""
    import warnings

    from . import blocks as blocks_mod
    from . import elevation as elev_mod

    log = log or (lambda m: None)
    origin = str(feed)
    if elevation_csv is not None and dem is not None:
        raise NetworkError("--elevation and --dem: give one elevation source, not both")
    with warnings.catch_warnings():  # gtfs-kit's own pandas performance warnings say nothing about the feed
        warnings.simplefilter("ignore")
        f = read_feed(feed)
        day = service_date(f, date, origin)
        trips = f.get_trips(day)
    types = parse_route_types(route_types) if not isinstance(route_types, set) else route_types
    routes = f.routes.copy()
    routes["route_type"] = pd.to_numeric(routes["route_type"], errors="coerce")
    if types is not None:
        routes = routes[routes["route_type"].isin(types)]
    trips = trips[trips["route_id"].isin(routes["route_id"])].copy()
    if trips.empty:
        raise NetworkError(f"{origin}: no trips on {day}" + ("" if types is None else f" of route types {route_types}"))
    stf = "stop_times.txt"
    st = f.stop_times.reset_index(drop=True)
    st["_line"] = np.arange(len(st)) + 2
    st = st[st["trip_id"].isin(trips["trip_id"])]
    shapes = f.shapes.reset_index(drop=True)
    shapes["_line"] = np.arange(len(shapes)) + 2
    stops = f.stops.set_index("stop_id")

    # trips: each needs a shape with points
    tlines = dict(zip(f.trips["trip_id"], np.arange(len(f.trips)) + 2))
    shape_ids = set(shapes["shape_id"])
    for tid, sid in zip(trips["trip_id"], trips["shape_id"]):
        if pd.isna(sid) or sid not in shape_ids:
            raise NetworkError(f"{origin}/trips.txt line {tlines.get(tid, '?')}: field 'shape_id': value "
                               f"{None if pd.isna(sid) else sid!r}: a shape without points in shapes.txt")
    shapes = shapes[shapes["shape_id"].isin(set(trips["shape_id"]))].sort_values(["shape_id", "shape_pt_sequence"])
    lat0, lon0 = float(shapes["shape_pt_lat"].mean()), float(shapes["shape_pt_lon"].mean())
    to_xy = _utm(lat0, lon0)
    geoms, shape_rows = {}, []
    from shapely.geometry import LineString

    has_dist = "shape_dist_traveled" in shapes.columns and "shape_dist_traveled" in st.columns
    for sid, g in shapes.groupby("shape_id", sort=True):
        if len(g) < 2:
            raise NetworkError(f"{origin}/shapes.txt line {int(g['_line'].iloc[0])}: field 'shape_id': value "
                               f"{sid!r}: a shape needs at least 2 points, it has {len(g)}")
        x, y = to_xy.transform(g["shape_pt_lon"].to_numpy(float), g["shape_pt_lat"].to_numpy(float))
        xy = np.column_stack([x, y])
        seg = np.hypot(*np.diff(xy, axis=0).T)
        geoms[sid] = (LineString(xy), np.concatenate([[0.0], np.cumsum(seg)]), g)
    scale = _dist_scale(geoms, origin) if has_dist else None

    for sid, (line, cum, g) in geoms.items():
        dist = cum
        if scale is not None and g["shape_dist_traveled"].notna().all():
            dist = g["shape_dist_traveled"].to_numpy(float) * scale
            bad = np.flatnonzero(np.diff(dist) < 0)
            if bad.size:
                r = g.iloc[bad[0] + 1]
                raise NetworkError(f"{origin}/shapes.txt line {int(r['_line'])}: field 'shape_dist_traveled': value "
                                   f"{r['shape_dist_traveled']!r}: goes backwards along shape {sid!r}")
            dist = dist - dist[0]
        geoms[sid] = (line, cum, g, dist)
        shape_rows.append(pd.DataFrame({"shape_id": sid, "point": np.arange(len(g)),
                                        "lat": g["shape_pt_lat"].to_numpy(float),
                                        "lon": g["shape_pt_lon"].to_numpy(float), "dist_m": dist}))
    shapes_out = pd.concat(shape_rows, ignore_index=True)

    # stop times: times in order, stops on the shape
    st = st.sort_values(["trip_id", "stop_sequence"])
    shape_of = dict(zip(trips["trip_id"], trips["shape_id"]))
    stop_xy = {}
    missing = set(st["stop_id"]) - set(stops.index)
    if missing:
        r = st[st["stop_id"].isin(missing)].iloc[0]
        raise NetworkError(f"{origin}/{stf} line {int(r['_line'])}: field 'stop_id': value {r['stop_id']!r}: "
                           "not in stops.txt")
    for sid_, row in stops.iterrows():
        stop_xy[sid_] = to_xy.transform(float(row["stop_lon"]), float(row["stop_lat"]))
    rows, trip_rows, cache = [], [], {}
    for tid, g in st.groupby("trip_id", sort=False):
        lines = g["_line"].to_numpy()
        if len(g) < 2:
            raise NetworkError(f"{origin}/{stf} line {int(lines[0])}: field 'trip_id': value {tid!r}: a trip needs "
                               f"at least 2 stops, it has {len(g)}")
        arr = np.full(len(g), np.nan)
        dep = np.full(len(g), np.nan)
        for i, (a, d, ln) in enumerate(zip(g["arrival_time"], g["departure_time"], lines)):
            a_ok, d_ok = isinstance(a, str) and a.strip(), isinstance(d, str) and d.strip()
            if a_ok or d_ok:
                arr[i] = _seconds(a if a_ok else d, stf, int(ln), "arrival_time" if a_ok else "departure_time")
                dep[i] = _seconds(d if d_ok else a, stf, int(ln), "departure_time" if d_ok else "arrival_time")
        for i in (0, len(g) - 1):
            if not np.isfinite(arr[i]):
                raise NetworkError(f"{origin}/{stf} line {int(lines[i])}: field 'arrival_time': value "
                                   f"{g['arrival_time'].iloc[i]!r}: the {'first' if i == 0 else 'last'} stop of "
                                   f"trip {tid!r} needs a time")
        timed = np.flatnonzero(np.isfinite(arr))
        for i in range(len(g)):
            if not np.isfinite(arr[i]):
                continue
            if dep[i] < arr[i]:
                raise NetworkError(f"{origin}/{stf} line {int(lines[i])}: field 'departure_time': value "
                                   f"{g['departure_time'].iloc[i]!r}: before its arrival_time "
                                   f"{g['arrival_time'].iloc[i]!r} (times go backwards in trip {tid!r})")
            prev = timed[timed < i]
            if prev.size and arr[i] < dep[prev[-1]]:
                j = prev[-1]
                raise NetworkError(f"{origin}/{stf} line {int(lines[i])}: field 'arrival_time': value "
                                   f"{g['arrival_time'].iloc[i]!r}: before the previous stop's departure "
                                   f"{g['departure_time'].iloc[j]!r} (times go backwards in trip {tid!r})")
        sid = shape_of[tid]
        line, cum, sg, sdist = geoms[sid]
        key = (sid, tuple(g["stop_id"]))
        use_given = scale is not None and g["shape_dist_traveled"].notna().all()
        if use_given:
            d = g["shape_dist_traveled"].to_numpy(float) * scale
            d = d - (sg["shape_dist_traveled"].to_numpy(float)[0] * scale)
            offs = np.array([line.distance(_point(stop_xy[s])) for s in g["stop_id"]])
            back = np.flatnonzero(np.diff(d) < 0)
            if back.size:
                i = back[0] + 1
                raise NetworkError(f"{origin}/{stf} line {int(lines[i])}: field 'shape_dist_traveled': value "
                                   f"{g['shape_dist_traveled'].iloc[i]!r}: goes backwards in trip {tid!r}")
        else:
            if key not in cache:
                cache[key] = _project_in_order(line, cum, sdist, [stop_xy[s] for s in g["stop_id"]])
            d, offs = cache[key]
        far = np.flatnonzero(offs > max_stop_offset_m)
        if far.size:
            i = far[0]
            raise NetworkError(f"{origin}/{stf} line {int(lines[i])}: field 'stop_id': value {g['stop_id'].iloc[i]!r}: "
                               f"{offs[i]:.0f} m from shape {sid!r} of trip {tid!r} (at most {max_stop_offset_m:g} m)")
        if timed.size < len(g):  # stops without times (not timepoints): by distance between the timed ones
            gap = ~np.isfinite(arr)
            # between timed stops the bus runs from one's departure to the next one's arrival
            for i in np.flatnonzero(gap):
                j, k = timed[timed < i][-1], timed[timed > i][0]
                span = d[k] - d[j]
                w = (d[i] - d[j]) / span if span > 0 else (i - j) / (k - j)
                arr[i] = dep[j] + w * (arr[k] - dep[j])
            dep[gap] = arr[gap]
        rows.append(pd.DataFrame({"trip_id": tid, "stop_index": np.arange(len(g)), "stop_id": g["stop_id"].to_numpy(),
                                  "arrival_s": arr, "departure_s": dep, "dist_m": d, "offset_m": offs}))
        trip_rows.append((tid, str(g["stop_id"].iloc[0]), str(g["stop_id"].iloc[-1]), float(dep[0]), float(arr[-1]),
                          float(d[-1] - d[0]), len(g)))
    stop_times = pd.concat(rows, ignore_index=True)
    info = pd.DataFrame(trip_rows, columns=["trip_id", "first_stop_id", "last_stop_id", "start_s", "end_s",
                                            "distance_m", "n_stops"])
    rcols = ["route_id", "route_type"] + [c for c in ("route_short_name",) if c in routes.columns]
    t = trips.merge(routes[rcols], on="route_id", how="left").merge(info, on="trip_id", how="inner")
    if "route_short_name" not in t.columns:
        t["route_short_name"] = t["route_id"]
    for c in ("direction_id", "block_id"):
        if c not in t.columns:
            t[c] = pd.NA
    t["direction_id"] = pd.to_numeric(t["direction_id"], errors="coerce").fillna(0).astype(int)
    t["block_id"] = t["block_id"].astype("string").fillna("")
    t["route_short_name"] = t["route_short_name"].astype("string").fillna(t["route_id"].astype("string"))
    t["route_type"] = t["route_type"].astype(int)
    keep = ["trip_id", "route_id", "route_short_name", "route_type", "direction_id", "service_id", "shape_id",
            "block_id", "first_stop_id", "last_stop_id", "start_s", "end_s", "distance_m", "n_stops"]
    t = t[keep].sort_values(["start_s", "trip_id"]).reset_index(drop=True)
    for c in ("trip_id", "route_id", "service_id", "shape_id", "first_stop_id", "last_stop_id"):
        t[c] = t[c].astype(str)

    # elevation
    used = sorted(geoms)
    if elevation_csv is not None:
        elevation = elev_mod.from_csv(elevation_csv, set(f.shapes["shape_id"]), used)
        source = f"csv:{elevation_csv}"
    elif dem is not None:
        elevation = elev_mod.from_dem(dem, {s: (geoms[s][2], geoms[s][3]) for s in used})
        source = f"dem:{dem}"
    else:
        elevation = pd.DataFrame({"shape_id": pd.Series([], dtype=str), "dist_m": pd.Series([], dtype=float),
                                  "elevation_m": pd.Series([], dtype=float)})
        source = "flat"
        log(f"{origin}: no elevation given (--elevation CSV or --dem TIF): every route is flat")
    shapes_out["elevation_m"] = np.nan
    for sid, e in elevation.groupby("shape_id"):
        m = shapes_out["shape_id"] == sid
        shapes_out.loc[m, "elevation_m"] = np.interp(shapes_out.loc[m, "dist_m"], e["dist_m"], e["elevation_m"])

    stops_out = pd.DataFrame({"stop_id": stops.index.astype(str),
                              "stop_name": stops["stop_name"].astype(str).to_numpy() if "stop_name" in stops.columns
                              else stops.index.astype(str),
                              "lat": stops["stop_lat"].to_numpy(float), "lon": stops["stop_lon"].to_numpy(float)})
    stops_out = stops_out[stops_out["stop_id"].isin(set(stop_times["stop_id"]))].reset_index(drop=True)
    rule = block_rule or blocks_mod.BlockRule()
    blocks = blocks_mod.make_blocks(t, stops_out, rule, blocks_csv=blocks_csv)
    given = blocks[(blocks["source"] != "formed") & (blocks["deadhead_m"] > 0)]
    if len(given):
        late = blocks_mod.late_deadheads(blocks, t)
        log(f"{origin}: {len(given)} deadheads between the termini of given blocks, estimated by the block rule "
            f"({rule.deadhead_detour} x the straight line at {rule.deadhead_speed_kmh} km/h; median "
            f"{given['deadhead_m'].median() / 1000:.2f} km); {late} of them take longer than their scheduled gap "
            "(the next trip starts late)")
    meta = {"feed": str(Path(feed).resolve()), "date": day, "route_types": sorted(types) if types else None,
            "elevation": source, "max_stop_offset_m": max_stop_offset_m,
            "distances": "shape_dist_traveled" if scale is not None else "projected",
            "shape_dist_unit_m": scale, "block_rule": rule.to_dict(),
            "blocks": blocks_mod.block_sources(blocks), "n_trips": len(t), "n_routes": int(t["route_id"].nunique())}
    return Network(trips=t, stop_times=stop_times, shapes=shapes_out, elevation=elevation, stops=stops_out,
                   blocks=blocks, meta=meta)


def _point(xy):
    from shapely.geometry import Point

    return Point(xy)


def _dist_scale(geoms, origin: str) -> float:
    """Metres per unit of shape_dist_traveled: the unit closest to the measured shape lengths."""
    ratios = []
    for sid, (line, cum, g) in geoms.items():
        s = g["shape_dist_traveled"].to_numpy(float)
        if np.isfinite(s).all() and s[-1] - s[0] > 0:
            ratios.append(cum[-1] / (s[-1] - s[0]))
    if not ratios:
        return UNIT_M["m"]
    r = float(np.median(ratios))
    unit = min(UNIT_M, key=lambda u: abs(math.log(r / UNIT_M[u])))
    if abs(math.log(r / UNIT_M[unit])) > math.log(1.5):
        raise NetworkError(f"{origin}/shapes.txt: field 'shape_dist_traveled': the shapes measure {r:.4g} m per "
                           f"unit, not m, km, mi or ft")
    return UNIT_M[unit]


def _project_in_order(line, cum: np.ndarray, dist: np.ndarray, points) -> tuple[np.ndarray, np.ndarray]:
    """Each stop's distance along the shape (in the shape's own distance measure) and its offset (m).

    The stops keep their order along the shape: every stop has candidate places (the nearest point of each
    stretch of the shape that passes it, and both ends of the shape), and the sequence of places that never
    goes backwards with the least summed offset is taken (dynamic programming), so loops and shapes that
    pass a stop twice put each stop on the right pass.
    """
    xy = np.asarray(line.coords)[:, :2]
    a, b = xy[:-1], xy[1:]
    seg = b - a
    seg_len2 = np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    seg_len = np.sqrt(seg_len2)
    cands = []
    for p in points:
        p = np.asarray(p, float)
        t = np.clip(np.einsum("ij,ij->i", p - a, seg) / seg_len2, 0.0, 1.0)
        q = a + t[:, None] * seg
        off = np.hypot(*(q - p).T)
        pos = cum[:-1] + t * seg_len
        # local minima of the offset along the shape: one candidate per pass
        left = np.concatenate([[np.inf], off[:-1]])
        right = np.concatenate([off[1:], [np.inf]])
        idx = np.flatnonzero((off <= left) & (off < right))
        c_pos = np.concatenate([pos[idx], [0.0, cum[-1]]])
        c_off = np.concatenate([off[idx], [np.hypot(*(xy[0] - p)), np.hypot(*(xy[-1] - p))]])
        cands.append((c_pos, c_off))
    # dynamic programming over the candidates, positions non-decreasing
    cost = cands[0][1].copy()
    back = []
    for j in range(1, len(cands)):
        pp, _ = cands[j - 1]
        cp, co = cands[j]
        ok = pp[None, :] <= cp[:, None] + 1e-6
        total = np.where(ok, cost[None, :], np.inf)
        arg = np.argmin(total, axis=1)
        cost = total[np.arange(cp.size), arg] + co
        back.append(arg)
    k = int(np.argmin(cost))
    chosen = [k]
    for arg in reversed(back):
        k = int(arg[k])
        chosen.append(k)
    chosen.reverse()
    d = np.array([cands[j][0][k] for j, k in enumerate(chosen)])
    offs = np.array([cands[j][1][k] for j, k in enumerate(chosen)])
    return np.interp(d, cum, dist), offs
