"""A few Cairns routes through import, sweep and report; the report's figures checked for what they show."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ebus_mc.model import SimConfig
from ebus_mc.networks import import_feed, load_network, write_network
from ebus_mc.report.network import blocks_ranked, build_network_report, route_distributions, route_map
from ebus_mc.networks.sweep import NetworkSettings, run_network
from ebus_mc.noise.spec import load_spec
from ebus_mc.params import load_params

CAIRNS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gtfs" / "cairns" / "cairns_gtfs.zip"


@pytest.fixture(scope="module")
def cairns_run(tmp_path_factory):
    if not CAIRNS.is_file():
        pytest.skip(f"shared GTFS feed {CAIRNS} is absent")
    tmp = tmp_path_factory.mktemp("cairns")
    net = load_network(write_network(import_feed(CAIRNS, date="20140602"), tmp / "net"))
    # the two blocks with the least scheduled time: cheap, and blocks formed from the feed
    t = net.trips.set_index("trip_id")
    span = {b: float((t.loc[ids, "end_s"] - t.loc[ids, "start_s"]).sum()) for b, ids in net.block_trips().items()}
    chosen = sorted(span, key=span.get)[:2]
    out = run_network(net, load_spec("paper-2018"), n=8, out_dir=tmp / "run", config=SimConfig(dt=0.1),
                      settings=NetworkSettings(variants=1), block_ids=chosen, progress=False, params=load_params())
    return net, out, chosen


@pytest.mark.slow
def test_cairns_blocks_swept_and_reported(cairns_run):
    net, out, chosen = cairns_run
    trips = pd.read_parquet(out / "trips.parquet")
    ids = [t for b in chosen for t in net.block_trips()[b]]
    assert sorted(trips["trip_id"].unique()) == sorted(ids) and len(trips) == 8 * len(ids)
    s = json.loads((out / "network_summary.json").read_text())
    assert {b["block_id"] for b in s["blocks"]} == set(chosen)
    assert sum(sum(r["status_counts"].values()) for r in s["routes"]) == len(trips)   # every sample counted
    # distances as imported, covered by the simulated bus when the trip ran cleanly
    ok = trips[trips["status"] == "ok"]
    want = net.trips.set_index("trip_id").loc[ok["trip_id"], "distance_m"].to_numpy() / 1000
    assert np.allclose(ok["distance_km"], want, rtol=0.006)
    rep = build_network_report(out)
    for f in ("network_map.png", "network_routes.png", "network_blocks.png", "index.html", "infeasible.csv"):
        assert (rep / f).is_file(), f
    assert "Blocks, least likely to finish first" in (rep / "index.html").read_text()


def test_route_map_colours_are_the_p95_values_in_kwh_per_km():
    from ebus_mc.report.figures import _figure

    shapes = pd.DataFrame({"shape_id": ["a", "a", "b", "b"], "lat": [-16.9, -16.91, -16.92, -16.93],
                           "lon": [145.7, 145.71, 145.72, 145.74]})
    _, (ax,) = _figure()
    route_map(shapes, {"a": 1.2, "b": 1.9}, ax)
    lc = ax.collections[0]
    assert sorted(lc.get_array().tolist()) == [1.2, 1.9] and lc.norm.vmin == 1.2 and lc.norm.vmax == 1.9
    assert "kWh/km" in ax.figure.axes[-1].get_ylabel()            # the colour bar's unit
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < 145.7 and x1 > 145.74 and y0 < -16.93 and y1 > -16.9   # every shape inside the axes


def test_distributions_and_ranking_inside_their_axes():
    from ebus_mc.report.figures import _figure

    rng = np.random.default_rng(0)
    trips = pd.DataFrame({"route_short_name": ["1"] * 50 + ["2"] * 50, "direction_id": 0, "status": "ok",
                          "energy_per_km_kwh": np.concatenate([rng.normal(1.0, 0.1, 50), rng.normal(2.0, 0.2, 50)])})
    _, (ax,) = _figure()
    route_distributions(trips, ax)
    lo, hi = ax.get_ylim()
    assert "kWh/km" in ax.get_ylabel()
    assert lo <= np.quantile(trips["energy_per_km_kwh"][:50], 0.05) and hi >= np.quantile(trips["energy_per_km_kwh"][50:], 0.95)
    _, (ax,) = _figure()
    blocks_ranked([{"p_finish": 0.25}, {"p_finish": 1.0}], ax)
    heights = [p.get_height() for p in ax.patches]
    assert heights == [25.0, 100.0] and ax.get_ylim()[1] >= 100.0 and "%" in ax.get_ylabel()
    # ranked lowest first whatever the summary's order, and a block that never finishes is drawn (a point at 0)
    _, (ax,) = _figure()
    blocks_ranked([{"p_finish": 1.0}, {"p_finish": 0.0}, {"p_finish": 0.25}], ax)
    assert [p.get_height() for p in ax.patches] == [0.0, 25.0, 100.0]
    assert ax.lines[0].get_ydata().tolist() == [0.0, 25.0, 100.0]
