"""A late trip shortens the layover after it; what the layover cannot absorb starts the next trip late."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from ebus_mc.model import SimConfig
from ebus_mc.networks import import_feed
from ebus_mc.networks.sweep import NetworkSettings, run_network
from ebus_mc.noise.spec import load_spec
from ebus_mc.params import load_params
from network_feeds import write_feed

CFG = SimConfig(dt=0.1)
# no traffic spread, no signal stops: a trip's lateness is its timetable's, the same for every variant
EXACT = {"running_time_cv": 0.0, "signal_stops_per_km": 0.0}


def SETTINGS(charger):
    # from half full, so that the 50 kW charger is not held back by the window's top
    return NetworkSettings(variants=2, chargers=((charger, 50.0),), depot_soc=0.5)


@pytest.fixture(scope="module")
def late_and_slack(tmp_path_factory):
    """Block A: T1 and T2 scheduled faster than the bus can drive (20 s for 600 m, 30 s for 900 m), 10 min
    after T1 and 20 s after T2 (its 130 s scheduled dwell is kept); block B: the same street with slack, 10 min between its trips. Every
    mission of one length bucket (under 300 s)."""
    trips = [("T1", 0, [("08:00:00", "08:00:00"), ("08:00:20", "08:02:30"), ("08:03:00", "08:03:00")]),
             ("T2", 1, [("08:13:00", "08:13:00"), ("08:13:20", "08:15:30"), ("08:16:00", "08:16:00")]),
             ("T3", 0, [("08:16:20", "08:16:20"), ("08:18:20", "08:18:50"), ("08:21:00", "08:21:00")]),
             ("S1", 0, [("08:00:00", "08:00:00"), ("08:02:00", "08:02:30"), ("08:04:40", "08:04:40")]),
             ("S2", 1, [("08:14:40", "08:14:40"), ("08:17:00", "08:17:30"), ("08:19:20", "08:19:20")])]
    folder = tmp_path_factory.mktemp("late")
    blocks = folder / "blocks.csv"
    blocks.write_text("block_id,trip_id\nA,T1\nA,T2\nA,T3\nB,S1\nB,S2\n")
    net = import_feed(write_feed(folder / "f", trips=trips), date="20240102", blocks_csv=blocks)
    charger = net.trip("T1")["last_stop_id"]     # where T1 and S1 end: their layovers charge
    out = run_network(net, load_spec("paper-2018"), n=8, out_dir=folder / "run", config=CFG, progress=False,
                      settings=SETTINGS(charger), schedule=EXACT,
                      params=load_params())
    return net, out, pd.read_parquet(out / "trips.parquet")


def net_of(fixture):
    return fixture[0]


def rows(trips, trip_id):
    return trips[trips["trip_id"] == trip_id].sort_values("sample").reset_index(drop=True)


def test_a_late_arrival_shortens_the_layover_and_its_charge(late_and_slack):
    _, _, trips = late_and_slack
    # (a heavy sample may not follow a stretch at the bus's limits: 'incomplete', counted; the layover rule is
    # the same for it)
    assert trips["duration_s"].max() < 300.0
    t1, t2, t3, s1 = (rows(trips, t) for t in ("T1", "T2", "T3", "S1"))
    late = t1["behind_schedule_s"].to_numpy()
    assert np.all(late > 30.0) and np.all(late < 600.0)
    assert np.all(t1["start_late_s"] == 0.0) and np.array_equal(t1["end_late_s"], late)
    assert np.all(t1["layover_scheduled_s"] == 600.0)
    assert np.array_equal(t1["layover_s"].to_numpy(), 600.0 - late)   # 10 min less the lateness
    assert np.all(t2["start_late_s"] == 0.0)                            # the layover took it all
    # the same scheduled layover with slack charges for the whole 10 min; the late one for less
    assert np.all(s1["behind_schedule_s"] == 0.0) and np.all(s1["layover_s"] == 600.0)
    c_late, c_slack = t1["layover_charged_kwh"].to_numpy(), s1["layover_charged_kwh"].to_numpy()
    assert np.all(c_slack > 0) and np.all(c_late < c_slack)
    # at a constant 50 kW - 5 kW, below the BMS limit and the window's top, the charge is the power times the
    # time: proportional to it but for float32 rounding over the layover's sub-steps (measured 1e-6)
    assert np.allclose(c_late / c_slack, (600.0 - late) / 600.0, rtol=1e-4)
    # T2 is later than its 20 s layover: no layover (no aux draw, the SOC as it arrived), T3 starts late by the rest
    l2 = t2["end_late_s"].to_numpy()
    assert np.all(l2 > 20.0)
    assert np.all(t2["layover_s"] == 0.0) and np.all(t2["layover_charged_kwh"] == 0.0)
    assert np.array_equal(t2["layover_soc_end"].to_numpy(), t2["soc_end"].to_numpy())
    assert np.allclose(t3["start_late_s"].to_numpy(), l2 - 20.0)
    # T3's timetable has slack (2 min for 600 m, 130 s for 900 m): the late bus drives at its limits and makes
    # up what the slack allows; it arrives on time where the slack covers the late start
    from ebus_mc.networks.missions import schedule_mission
    from ebus_mc.networks.sweep import mission_seed, network_spec, spec_schedule

    net, spec = net_of(late_and_slack), load_spec("paper-2018")
    style, sch = network_spec(spec)[1], spec_schedule(spec, EXACT)
    made = [schedule_mission(net, "T3", style, mission_seed(0, list(net.trips["trip_id"]).index("T3"), v), sch,
                             params=load_params()).meta for v in (0, 1)]
    slack = np.array([made[v]["slack_s"] for v in t3["variant"]])
    behind = np.array([made[v]["behind_schedule_s"][-1] for v in t3["variant"]])
    assert np.all(slack > 60.0) and np.array_equal(behind, t3["behind_schedule_s"].to_numpy())
    start = t3["start_late_s"].to_numpy()
    assert np.allclose(t3["end_late_s"].to_numpy(), np.maximum(np.maximum(behind, 0.0), start - slack), atol=1e-9)
    assert np.all(t3["end_late_s"].to_numpy() < start)                  # made up, not carried
    assert np.all(np.isnan(t3["layover_s"]))                           # the block's last trip


def block_day(net, block_id, trip_ids):
    """(the sizing Block, its charger powers, the pack of its samples) as the sweep builds them."""
    from ebus_mc.networks.day import sizing_block
    from ebus_mc.networks.sweep import block_seed
    from ebus_mc.sizing.run import block_pack, trip_tables

    st = SETTINGS(net.trip("T1")["last_stop_id"])
    blk, powers = sizing_block(net, block_id, trip_ids, st)
    spec = load_spec("paper-2018")
    table, _ = trip_tables(spec, blk, 8, "sobol", block_seed(0, list(net.block_trips()).index(block_id)))
    return blk, powers, block_pack(blk, spec, load_params(), table)


def test_a_block_with_slack_keeps_its_scheduled_layover_bit_for_bit(late_and_slack):
    from ebus_mc.sizing.charging import layover

    net, _, trips = late_and_slack
    s1 = rows(trips, "S1")
    assert np.all(rows(trips, "S2")["start_late_s"] == 0.0)
    # the layover as it was computed before late arrivals counted: the scheduled 600 s for every sample
    blk, powers, pack = block_day(net, "B", ["S1", "S2"])
    old = layover(s1["soc_end"].to_numpy(), 600.0, powers[0] * 1e3, 5e3, pack, soc_max=blk.soc_max)
    assert np.array_equal(s1["layover_soc_end"].to_numpy(), old.soc)
    assert np.array_equal(s1["layover_charged_kwh"].to_numpy(), old.charged_kwh)


def test_sizing_replays_each_samples_own_layover(late_and_slack):
    from ebus_mc.networks.day import wide
    from ebus_mc.sizing.analysis import replay

    net, _, trips = late_and_slack
    blk, _, pack = block_day(net, "A", ["T1", "T2", "T3"])
    samples = wide(trips[trips["block_id"] == "A"], blk)
    r = replay(samples, blk, pack, 50.0, socs=True)
    # the replay at the sweep's own charger power retraces the sweep's SOC: the shortened layovers
    for k, tid in ((1, "T2"), (2, "T3")):
        assert np.allclose(r["soc_start"][0, :, k], rows(trips, tid)["soc_start"].to_numpy(), rtol=0, atol=1e-9)
    # with the scheduled 10 min instead, T2 would start higher
    full = replay(samples.drop(columns=["layover1_duration_s", "layover2_duration_s"]), blk, pack, 50.0, socs=True)
    assert np.all(full["soc_start"][0, :, 1] > r["soc_start"][0, :, 1] + 1e-4)
