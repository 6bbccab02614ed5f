"""Missions from a timetable: each segment driven in its scheduled running time, the shape's length covered."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ebus_mc.cycles.core import cumulative_distance_m
from ebus_mc.cycles.stats import cycle_stats
from ebus_mc.networks import import_feed
from ebus_mc.networks.missions import ScheduleFactors, catch_up_running_times, schedule_mission
from network_feeds import write_feed

GTFS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "gtfs"


def segment_times(cycle, positions):
    """(leave stop j, reach stop j+1) times of the cycle at the given stop positions (m): the last and the
    first sample of standing still (speed exactly 0) at the two stops."""
    x = cumulative_distance_m(cycle.time_s, cycle.speed_mps)
    t, still = cycle.time_s, cycle.speed_mps == 0.0
    out = []
    for a, b in zip(positions[:-1], positions[1:]):
        leave = t[np.flatnonzero(still & (x <= a + 0.5))[-1]]
        reach = t[np.flatnonzero(still & (x >= b - 0.5))[0]]
        out.append((leave, reach))
    return np.array(out)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    trips = [("T1", 0, [("08:00:00", "08:00:00"), ("08:02:00", "08:02:30"), ("08:05:00", "08:05:00")]),
             ("T2", 1, [("08:12:00", "08:12:00"), ("08:14:30", "08:14:30"), ("08:17:00", "08:17:00")])]
    return import_feed(write_feed(tmp_path_factory.mktemp("feed") / "f", trips=trips), date="20240102")


def test_segments_take_their_scheduled_running_times_without_traffic(tiny):
    sch = ScheduleFactors(running_time_cv=0.0, signal_stops_per_km=0.0)
    c = schedule_mission(tiny, "T1", seed=3, schedule=sch)
    m = c.meta
    times = segment_times(c, m["stop_positions_m"])
    run = times[:, 1] - times[:, 0]
    assert m["scheduled_running_s"] == [120.0, 150.0]
    assert np.allclose(run, m["scheduled_running_s"], atol=0.3)       # 0.1 s grid and the smoothing's rounding
    assert times[1, 0] - times[0, 1] == pytest.approx(30.0, abs=0.3)  # the scheduled dwell
    assert c.duration_s == pytest.approx(m["scheduled_duration_s"], abs=1.0)
    assert c.distance_m == pytest.approx(tiny.trip("T1")["distance_m"], abs=1.0)
    assert m["segments_late"] == 0


def test_zero_scheduled_dwell_is_drawn_and_taken_from_the_running_time(tiny):
    sch = ScheduleFactors(running_time_cv=0.0, signal_stops_per_km=0.0)
    c = schedule_mission(tiny, "T2", seed=3, schedule=sch)
    m = c.meta
    assert m["dwell_drawn"] == [True] and m["dwell_s"][0] > 0
    times = segment_times(c, m["stop_positions_m"])
    # the stop-to-stop schedule (2.5 min each) is kept: arrival at the last stop on time
    assert times[1, 1] - times[0, 0] == pytest.approx(300.0, abs=0.5)
    assert times[1, 0] - times[0, 1] == pytest.approx(m["dwell_s"][0], abs=0.3)


def test_traffic_factor_spread_and_determinism(tiny):
    cv = 0.15
    sch = ScheduleFactors(running_time_cv=cv, signal_stops_per_km=2.0)
    sigma = math.sqrt(math.log1p(cv * cv))
    ratios = []
    for seed in range(6):
        c = schedule_mission(tiny, "T1", seed=seed, schedule=sch)
        m = c.meta
        run = np.diff(segment_times(c, m["stop_positions_m"]), axis=1)[:, 0]
        on_time = np.asarray(m["behind_schedule_s"]) < 1e-6
        # where the bus keeps its timetable, it takes the drawn running time (traffic factor x schedule)
        assert np.allclose(run[on_time], np.asarray(m["running_s"])[on_time], atol=0.5)
        ratios += list(run[on_time] / np.asarray(m["scheduled_running_s"])[on_time])
        assert c.distance_m == pytest.approx(tiny.trip("T1")["distance_m"], abs=1.0)
    r = np.asarray(ratios)
    # within the traffic factor's spread (lognormal, mean 1): every ratio inside +-4 sigma, and they do vary
    assert np.all(np.abs(np.log(r) + 0.5 * sigma * sigma) < 4 * sigma) and r.std() > 0.3 * cv
    a = schedule_mission(tiny, "T1", seed=5, schedule=sch)
    b = schedule_mission(tiny, "T1", seed=5, schedule=sch)
    assert np.array_equal(a.speed_mps, b.speed_mps) and np.array_equal(a.aux_power_w, b.aux_power_w)
    assert not np.array_equal(a.speed_mps, schedule_mission(tiny, "T1", seed=6, schedule=sch).speed_mps)


def test_catch_up_rule():
    run, behind = catch_up_running_times(np.array([0.0, 120.0, 60.0]), np.array([40.0, 50.0, 70.0]))
    assert np.allclose(run, [40.0, 80.0, 70.0]) and np.allclose(behind, [40.0, 0.0, 10.0])


def test_zurich_83_trips_follow_the_measured_times_and_climb(gtfs_ok=None):
    z = GTFS / "zurich-83"
    if not z.is_dir():
        pytest.skip(f"shared GTFS folder {z} is absent")
    net = import_feed(z, elevation_csv=z / "shape_elevation.csv")
    tid = net.trips["trip_id"].iloc[0]
    c = schedule_mission(net, tid, seed=0)
    s = cycle_stats(c)
    assert c.distance_m == pytest.approx(net.trip(tid)["distance_m"], rel=0.005)
    assert c.duration_s == pytest.approx(c.meta["scheduled_duration_s"], rel=0.03)
    assert s["stops"] >= net.trip(tid)["n_stops"] - 2
    # direction 0 climbs from Altstetten to Milchbuck (about 40-80 m net in the shared profile)
    assert 40.0 < s["elevation_net_m"] < 90.0


def test_capping_the_plan_is_planning_with_capped_limits():
    # the running-time search caps one plan a stretch instead of replanning: it must be the same plan
    from ebus_mc.cycles.synth import planner
    from ebus_mc.networks.missions import _capped

    rng = np.random.default_rng(3)
    road = planner.road_load(None)
    for trial in range(40):
        n = int(rng.integers(30, 600))
        vlim = (rng.uniform(4.0, 20.0) * (1 + 0.3 * np.sin(np.arange(n + 1) / rng.uniform(5, 50)))).tolist()
        grade = rng.uniform(-0.08, 0.08, n + 1).tolist()
        args = (0, n, rng.uniform(0.6, 1.5), rng.uniform(0.8, 1.6), [None, 8.0, 4.3][trial % 3],
                None if trial % 4 else 2.0, road, None if trial % 2 else (4.0, 0.5))
        v = np.asarray(planner.plan_stretch(vlim, grade, *args))
        for cap in rng.uniform(1.0, 22.0, 5):
            direct = np.asarray(planner.plan_stretch(np.minimum(vlim, cap).tolist(), grade, *args))
            assert np.array_equal(_capped(v, cap), direct)


def test_a_late_start_is_made_up_by_the_slack_as_the_catch_up_rule_drives():
    """late_after's closed form against the catch-up recursion run from a late departure: a bus L s late drives
    at its limits (the least times) until it is on time, a_j = max(A_j, a_{j-1} + fastest_j), a_0 = L."""
    from ebus_mc.networks.missions import catch_up_running_times, late_after

    rng = np.random.default_rng(3)
    for _ in range(200):
        m = int(rng.integers(1, 12))
        target = rng.uniform(10.0, 120.0, m)
        fastest = target * rng.uniform(0.5, 1.6, m)       # some segments tighter than the bus, some with slack
        start = float(rng.choice([0.0, rng.uniform(0.0, 300.0)]))
        sched = np.cumsum(target)
        prev = start
        for j in range(m):
            prev = max(sched[j], prev + fastest[j])
        direct = prev - sched[-1]
        _, behind = catch_up_running_times(target, fastest)
        got = late_after(start, behind[-1], target.sum() - fastest.sum())
        assert got == pytest.approx(direct, abs=1e-9)
        if start == 0.0:
            assert got == max(behind[-1], 0.0)
