"""ebus-mc network import: a GTFS feed into a folder of Parquet tables (distances, times, elevation, blocks)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ebus_mc.networks import BlockRule, NetworkError, import_feed, load_network, write_network
from network_feeds import LAT0, lon_at, write_feed

GTFS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gtfs"


def _geodesic(x_nominal):
    """Geodesic distance (WGS84) from the first stop of ``network_feeds`` to each of the others."""
    from pyproj import Geod

    g = Geod(ellps="WGS84")
    return np.array([g.inv(lon_at(0.0), LAT0, lon_at(x), LAT0)[2] for x in x_nominal])


def test_tiny_feed_projected_distances_times_and_flat_warning(tmp_path):
    feed = write_feed(tmp_path / "feed")
    said = []
    net = import_feed(feed, date="20240102", log=said.append)
    assert len(net.trips) == 2 and "flat" in said[0]
    st = net.stops_of("T1")
    # the stops along a straight shape: projected distances (UTM) against the geodesic ones, to UTM's scale error
    x = _geodesic([0.0, 600.0, 1500.0])
    assert np.allclose(st["dist_m"], x, rtol=1e-3)
    assert np.allclose(st["offset_m"], 0.0, atol=1.0)
    back = net.stops_of("T2")   # the return trip on the reversed shape
    assert np.allclose(back["dist_m"], x[-1] - x[::-1], rtol=1e-3)
    assert st["departure_s"].tolist()[1] - st["arrival_s"].tolist()[1] == 30.0
    t1 = net.trip("T1")
    assert t1["start_s"] == 8 * 3600 and t1["end_s"] == 8 * 3600 + 300 and abs(t1["distance_m"] - x[-1]) < 2
    assert net.meta["elevation"] == "flat" and net.elevation.empty


def test_net_folder_round_trip_and_pandas_readable(tmp_path):
    net = import_feed(write_feed(tmp_path / "feed"), date="20240102")
    out = write_network(net, tmp_path / "net")
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["network.json", *(f"{t}.parquet" for t in ("trips", "stop_times", "shapes", "elevation", "stops", "blocks"))])
    back = load_network(out)
    pd.testing.assert_frame_equal(back.trips, net.trips)
    assert pd.read_parquet(out / "stop_times.parquet").shape == net.stop_times.shape
    with pytest.raises(NetworkError, match="exists already"):
        write_network(net, out)


def test_shape_dist_traveled_in_km_is_read_in_metres(tmp_path):
    feed = write_feed(tmp_path / "feed", shape_dist=True)
    st = (tmp_path / "feed" / "stop_times.txt").read_text().splitlines()
    dist = {"P0": 0.0, "P1": 0.6, "P2": 1.5}
    rows = [st[0] + ",shape_dist_traveled"]
    for line in st[1:]:
        sid = line.split(",")[3]
        d = dist[sid] if line.startswith("T1") else 1.5 - dist[sid]
        rows.append(line + f",{d}")
    (feed / "stop_times.txt").write_text("\n".join(rows) + "\n")
    net = import_feed(feed, date="20240102")
    assert net.meta["distances"] == "shape_dist_traveled" and net.meta["shape_dist_unit_m"] == 1000.0
    assert np.allclose(net.stops_of("T1")["dist_m"], [0.0, 600.0, 1500.0], atol=1e-6)


def test_untimed_stops_interpolated_by_distance(tmp_path):
    trips = [("T1", 0, [("08:00:00", "08:00:00"), ("", ""), ("08:05:00", "08:05:00")])]
    net = import_feed(write_feed(tmp_path / "feed", trips=trips), date="20240102")
    st = net.stops_of("T1")
    assert st["arrival_s"].iloc[1] == pytest.approx(8 * 3600 + 300 * 600 / 1500, abs=0.5)


@pytest.mark.parametrize("kw, pattern", [
    ({"drop_file": "stops.txt"}, r"stops\.txt is missing"),
    ({"drop_column": ("stop_times.txt", "departure_time")}, r"stop_times\.txt: column 'departure_time' is missing"),
    ({"trips": [("T1", 0, [("08:00:00", "08:00:00"), ("08:02:00", "08:01:00"), ("08:05:00", "08:05:00")])]},
     r"stop_times\.txt line 3: field 'departure_time': value '08:01:00': before its arrival_time"),
    ({"trips": [("T1", 0, [("08:00:00", "08:03:00"), ("08:02:00", "08:02:00"), ("08:05:00", "08:05:00")])]},
     r"stop_times\.txt line 3: field 'arrival_time': value '08:02:00': before the previous stop's departure"),
    ({"stop_offset_m": 400.0}, r"stop_times\.txt line 3: field 'stop_id': value 'P1': 4\d\d m from shape 'S1'"),
    ({"extra_shape": True}, r"shapes\.txt line \d+: field 'shape_id': value 'S3': a shape needs at least 2 points"),
])
def test_bad_feed_one_line_naming_file_row_field_value_and_nothing_written(tmp_path, kw, pattern):
    feed = write_feed(tmp_path / "feed", **kw)
    out = tmp_path / "net"
    with pytest.raises(NetworkError, match=pattern) as e:
        write_network(import_feed(feed, date="20240102"), out)
    assert "\n" not in str(e.value)
    assert not out.exists() and not list(tmp_path.glob(".net*"))


def test_elevation_csv_for_an_unknown_shape_is_refused(tmp_path):
    feed = write_feed(tmp_path / "feed")
    csv = tmp_path / "elev.csv"
    csv.write_text("shape_id,shape_dist_traveled,elevation_m\nS1,0,400\nS1,1500,410\nS9,0,1\n")
    with pytest.raises(NetworkError, match=r"elev\.csv line 4: field 'shape_id': value 'S9': not a shape"):
        import_feed(feed, date="20240102", elevation_csv=csv)
    csv.write_text("shape_id,shape_dist_traveled,elevation_m\nS1,0,400\nS1,3000,430\n")
    net = import_feed(feed, date="20240102", elevation_csv=csv)
    s1 = net.shapes[net.shapes["shape_id"] == "S1"]
    assert np.allclose(s1["elevation_m"], 400 + 0.01 * s1["dist_m"])
    assert net.elevation_of("S2") is None and net.meta["elevation"].startswith("csv:")


def test_dem_sampled_along_the_shape(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    feed = write_feed(tmp_path / "feed")
    # a plane rising 20 m per km eastwards, 0.0001 deg cells, WGS84
    res = 1e-4
    west, north = 8.0 - 0.01, LAT0 + 0.01
    cols, rows = 400, 200
    lon_c = west + res * (np.arange(cols) + 0.5)
    x_m = (lon_c - 8.0) * 111_320.0 * math.cos(math.radians(LAT0))
    z = np.tile(500.0 + 0.02 * x_m, (rows, 1)).astype("float32")
    tif = tmp_path / "dem.tif"
    with rasterio.open(tif, "w", driver="GTiff", height=rows, width=cols, count=1, dtype="float32",
                       crs="EPSG:4326", transform=from_origin(west, north, res, res), nodata=-9999.0) as ds:
        ds.write(z, 1)
    net = import_feed(feed, date="20240102", dem=tif)
    e = net.elevation_of("S1")
    # the plane in the test's own metres: 0.02 x nominal metres; the shape's metres are geodesic
    scale = 1500.0 / _geodesic([1500.0])[0]
    assert e["dist_m"].iloc[-1] == pytest.approx(1500.0 / scale, rel=1e-3)
    assert np.allclose(e["elevation_m"], 500.0 + 0.02 * e["dist_m"] * scale, atol=0.3)
    e2 = net.elevation_of("S2")   # the reversed shape falls
    assert e2["elevation_m"].iloc[0] == pytest.approx(530.0, abs=0.3)
    small = tmp_path / "small.tif"
    with rasterio.open(small, "w", driver="GTiff", height=10, width=10, count=1, dtype="float32", crs="EPSG:4326",
                       transform=from_origin(west, north, res, res)) as ds:
        ds.write(z[:10, :10], 1)
    with pytest.raises(NetworkError, match=r"small\.tif: shape 'S1' at \d+ m .*outside the raster"):
        import_feed(feed, date="20240102", dem=small)


def test_blocks_formed_by_earliest_free_vehicle_after_min_layover(tmp_path):
    trips = [("A", 0, [("08:00:00", "08:00:00"), ("08:02:00", "08:02:00"), ("08:05:00", "08:05:00")]),
             ("B", 1, [("08:08:00", "08:08:00"), ("08:10:00", "08:10:00"), ("08:13:00", "08:13:00")]),
             ("C", 1, [("08:12:00", "08:12:00"), ("08:14:00", "08:14:00"), ("08:17:00", "08:17:00")]),
             ("D", 0, [("08:20:00", "08:20:00"), ("08:22:00", "08:22:00"), ("08:25:00", "08:25:00")])]
    feed = write_feed(tmp_path / "feed", trips=trips)
    net = import_feed(feed, date="20240102", block_rule=BlockRule(min_layover_s=300))
    blocks = net.block_trips()
    # B leaves 3 min after A arrives (< 5 min): a new vehicle; C (7 min) is A's; D: B's vehicle was free first
    assert sorted(blocks.values()) == [["A", "C"], ["B", "D"]]
    assert set(net.blocks["source"]) == {"formed"}
    net2 = import_feed(feed, date="20240102", block_rule=BlockRule(min_layover_s=60))
    assert sorted(net2.block_trips().values()) == [["A", "B", "D"], ["C"]]


def test_planner_blocks_csv_replaces_the_rule(tmp_path):
    feed = write_feed(tmp_path / "feed")
    csv = tmp_path / "blocks.csv"
    csv.write_text("block_id,trip_id\nX,T1\nX,T2\n")
    net = import_feed(feed, date="20240102", blocks_csv=csv)
    assert net.block_trips() == {"X": ["T1", "T2"]} and set(net.blocks["source"]) == {"csv"}
    csv.write_text("block_id,trip_id\nX,T1\nX,T9\n")
    with pytest.raises(NetworkError, match=r"blocks\.csv line 3: field 'trip_id': value 'T9'"):
        import_feed(feed, date="20240102", blocks_csv=csv)


@pytest.fixture(scope="module")
def gtfs_dir():
    if not GTFS.is_dir():
        pytest.skip(f"shared GTFS folder {GTFS} is absent")
    return GTFS


def test_cairns_weekday_every_trip_imported_blocks_formed(gtfs_dir):
    import gtfs_kit as gk

    feed = gtfs_dir / "cairns" / "cairns_gtfs.zip"
    net = import_feed(feed, date="20140602")
    expected = gk.read_feed(feed, dist_units="km").get_trips("20140602")
    assert set(net.trips["trip_id"]) == set(expected["trip_id"])
    # every trip in exactly one block, formed (the feed has no block_id); the blocks follow in time
    assert sorted(net.blocks["trip_id"]) == sorted(net.trips["trip_id"])
    assert set(net.blocks["source"]) == {"formed"}
    t = net.trips.set_index("trip_id")
    for ids in net.block_trips().values():
        for a, b in zip(ids, ids[1:]):
            assert t.at[b, "start_s"] >= t.at[a, "end_s"] + 300 - 1e-9
    # stops in order along their shapes and near them
    d = net.stop_times.groupby("trip_id")["dist_m"].apply(lambda s: np.all(np.diff(s.to_numpy()) >= -1e-6))
    assert d.all() and net.stop_times["offset_m"].max() < 150


def test_zurich_83_distances_from_the_feed_and_elevation_csv(gtfs_dir):
    z = gtfs_dir / "zurich-83"
    net = import_feed(z, elevation_csv=z / "shape_elevation.csv")
    assert len(net.trips) == 5 and net.meta["distances"] == "shape_dist_traveled"
    assert net.block_trips() == {net.trips["block_id"].iloc[0]: net.trips["trip_id"].tolist()}
    raw = pd.read_csv(z / "stop_times.txt")
    first = raw[raw["trip_id"] == net.trips["trip_id"].iloc[0]]
    assert np.allclose(net.stops_of(net.trips["trip_id"].iloc[0])["dist_m"], first["shape_dist_traveled"])
    assert set(net.elevation["shape_id"]) == {"83-0", "83-1"}


def test_cli_import_and_one_line_errors(tmp_path):
    from typer.testing import CliRunner

    from ebus_mc.cli import app

    feed = write_feed(tmp_path / "feed")
    r = CliRunner().invoke(app, ["network", "import", str(feed), "--out", str(tmp_path / "net"), "--date", "20240102"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "net" / "trips.parquet").is_file() and "2 trips on 1 routes" in r.output
    bad = write_feed(tmp_path / "bad", drop_column=("stops.txt", "stop_lat"))
    r = CliRunner().invoke(app, ["network", "import", str(bad), "--out", str(tmp_path / "net2")])
    assert r.exit_code == 2 and "column 'stop_lat' is missing" in r.output and not (tmp_path / "net2").exists()
    r = CliRunner().invoke(app, ["network", "sweep", str(tmp_path / "net"), "--out", str(tmp_path / "run"),
                                 "--charger", "P2:150"])
    assert r.exit_code == 2 and "expected STOP_ID=KW" in r.output
    r = CliRunner().invoke(app, ["network", "sweep", str(tmp_path / "net"), "--out", str(tmp_path / "run"),
                                 "--charger", "NOPE=150", "-n", "8"])
    assert r.exit_code == 2 and "stop 'NOPE' is not a stop of the network" in r.output


def test_loop_shape_keeps_its_stops_in_order(tmp_path):
    """A loop that comes back past its first stops: each stop on its own pass, even where a later pass of the
    shape is nearer to it (stop B is 16 m from the first leg and 14 m from the last one)."""
    feed = write_feed(tmp_path / "feed")
    m_lat = 111_200.0
    corners = [(0, 0), (1000, 0), (1000, 300), (0, 300), (0, 30), (60, 30)]
    pts = []
    for (x0, y0), (x1, y1) in zip(corners, corners[1:]):
        for k in range(10):
            pts.append((x0 + (x1 - x0) * k / 10, y0 + (y1 - y0) * k / 10))
    pts.append(corners[-1])
    lines = ["shape_id,shape_pt_lat,shape_pt_lon,shape_pt_sequence"]
    for i, (x, y) in enumerate(pts):
        lines.append(f"L,{LAT0 + y / m_lat:.7f},{lon_at(x):.7f},{i + 1}")
    (feed / "shapes.txt").write_text("\n".join(lines) + "\n")
    stops = {"A": (0, 0), "B": (50, 16), "C": (1000, 150), "D": (100, 300), "E": (55, 30)}
    (feed / "stops.txt").write_text("stop_id,stop_name,stop_lat,stop_lon\n" + "".join(
        f"{k},{k},{LAT0 + y / m_lat:.7f},{lon_at(x):.7f}\n" for k, (x, y) in stops.items()))
    (feed / "trips.txt").write_text("route_id,service_id,trip_id,direction_id,shape_id\nR1,WD,T1,0,L\n")
    (feed / "stop_times.txt").write_text(
        "trip_id,arrival_time,departure_time,stop_id,stop_sequence\n" + "".join(
            f"T1,08:{2 * i:02d}:00,08:{2 * i:02d}:00,{k},{i + 1}\n" for i, k in enumerate(stops)))
    net = import_feed(feed, date="20240102")
    st = net.stops_of("T1")
    # along the loop: B on the first leg, C on the east leg, D on the west leg, E on the last leg
    assert np.allclose(st["dist_m"], [0.0, 50.0, 1150.0, 2200.0, 2625.0], rtol=3e-3, atol=1.0)
    assert st["offset_m"].iloc[1] == pytest.approx(16.0, abs=0.5)


def test_a_feed_is_resolved_by_the_registry(tmp_path, monkeypatch):
    write_feed(tmp_path / "feeds" / "tiny")
    monkeypatch.setenv("EBUS_MC_NETWORKS_DIR", str(tmp_path / "feeds"))
    assert len(import_feed("tiny", date="20240102").trips) == 2
    with pytest.raises(NetworkError, match=r"network file .*nope\.zip: not found"):
        import_feed(tmp_path / "nope.zip")
