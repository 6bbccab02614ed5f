"""Route statistics: definitions on hand-made cycles, and the built-ins against the paper.

Targets: Vepsalainen et al. (2018) Table 2 (the measured Espoo line 11 route) and
Table 6 (the synthetic best and worst cases), and
../shared/reference/validation-route-facts.md (elevation, standstill, aux power).
"""

from __future__ import annotations

import numpy as np
import pytest

from ebus_mc.cycles.core import Cycle, flat_grade
from ebus_mc.cycles.io import load_cycle, repo_cycles_dir
from ebus_mc.cycles.stats import DRIVING_KEYS, TABLE2_KEYS, cycle_stats, driving_stats, stop_episodes
from ebus_mc.cycles.synth import write_builtins

TABLE2 = {"duration_s": 1548, "distance_km": 10.4, "mean_speed_kmh": 24.2, "max_speed_kmh": 59.0, "stops": 18,
          "stops_per_km": 1.7, "max_accel_mps2": 1.67, "max_decel_mps2": 2.57}


def make(speed, dt=1.0, grade=None) -> Cycle:
    v = np.asarray(speed, dtype=float)
    gx, g = flat_grade() if grade is None else grade
    return Cycle(name="t", time_s=np.arange(v.size) * dt, speed_mps=v, grade_distance_m=gx, grade=g)


# ---------------------------------------------------------------------------
# definitions
# ---------------------------------------------------------------------------

def test_stop_definition_initial_final_and_jitter():
    v = [0, 0, 0, 2, 4, 4, 2, 0, 0, 0, 0.05, 0, 0, 2, 4, 2, 0.02, 0, 3, 6, 6, 3, 0]
    s = cycle_stats(make(v))
    # initial standstill: not a stop; t=7..12 is one stop (the 0.05 m/s creep is still standstill);
    # t=16..17 a second; the final standstill at t=22 a third
    assert s["stops"] == 3
    assert stop_episodes(np.arange(len(v)), np.asarray(v, float))[0] == (7, 12)
    # a creep of less than 5 m between two standstills does not make a new stop
    v2 = [0, 3, 6, 3, 0, 0, 0.5, 0.5, 0, 0, 3, 6, 3, 0]
    assert cycle_stats(make(v2))["stops"] == 2
    assert cycle_stats(make([0, 1, 2, 3, 3]))["stops"] == 0


def test_speeds_accelerations_and_shares():
    v = [0, 0, 1, 3, 4, 4, 4, 1, 0, 0]
    s = cycle_stats(make(v, dt=0.5))
    assert s["duration_s"] == 4.5
    assert s["distance_km"] * 1000 == pytest.approx(np.trapezoid(v, dx=0.5))
    assert s["mean_speed_kmh"] == pytest.approx(s["distance_km"] * 1000 / 4.5 * 3.6)
    assert s["max_speed_kmh"] == pytest.approx(14.4)
    assert s["max_accel_mps2"] == pytest.approx(4.0)    # 1 -> 3 in 0.5 s
    assert s["max_decel_mps2"] == pytest.approx(6.0)    # 4 -> 1 in 0.5 s, a positive magnitude
    assert s["standstill_share"] == pytest.approx(1.0 / 4.5)  # intervals 0-0.5 and 4.0-4.5
    assert list(s)[:8] == list(TABLE2_KEYS)


def test_driving_stats_on_a_one_hertz_trapezoid():
    # t = 0..8 s; central differences a = 0, 1, 2, 1, 0, -1, -2, -1, 0 (one-sided at the ends)
    s = driving_stats(np.arange(9.0), np.array([0, 0, 2, 4, 4, 4, 2, 0, 0], dtype=float))
    # standstill: samples 0, 1, 7, 8 (v < 0.1 whatever a); accelerating 2, 3; cruising 4; braking 5, 6
    assert (s["share_accel"], s["share_decel"], s["share_cruise"], s["share_standstill"]) == \
        pytest.approx((2 / 9, 2 / 9, 1 / 9, 4 / 9))
    assert s["mean_accel_mps2"] == pytest.approx(1.5) and s["mean_decel_mps2"] == pytest.approx(1.5)
    assert s["p95_accel_mps2"] == pytest.approx(1.95) and s["p95_decel_mps2"] == pytest.approx(1.95)  # of [1, 2]
    # distance (trapezoid) 0 + 1 + 3 + 4 + 4 + 3 + 1 + 0 = 16 m
    assert s["rpa_mps2"] == pytest.approx((2 * 2 + 4 * 1) / 16)      # sum v a+ over 16 m
    assert s["pke_mps2"] == pytest.approx((4 + 12) / 16)              # v^2: 0, 0, 4, 16, 16, 16, 4, 0, 0
    assert s["aero_speed2_m2ps2"] == pytest.approx((8 + 3 * 64 + 8) / 16)
    assert s["ki_per_km"] == pytest.approx(0.5 * 1.0 / 13.0 * 1000)
    assert s["standstill_events"] == 2
    assert s["standstill_median_s"] == 2.0 and s["standstill_mean_s"] == 2.0


def test_driving_stats_closed_forms_of_a_10_hz_trapezoid():
    # 10 s still, 0.5 m/s2 for 20 s to 10 m/s, 60 s cruise, 1 m/s2 braking for 10 s, 10 s still (10 Hz)
    t = np.round(np.arange(0, 1100.5) * 0.1, 9)
    v = np.interp(t, [0, 10, 30, 90, 100, 110], [0, 0, 10, 10, 0, 0])
    s = driving_stats(t, v)
    # 1 s samples 0..110: accelerating 11..30 (a = 0.5, at 30 s the corner gives 0.25), cruising 31..89,
    # braking 90..99 (a = -1, at 90 s the corner gives -0.5), standstill 0..10 and 100..110
    assert s["share_accel"] == pytest.approx(20 / 111) and s["share_cruise"] == pytest.approx(59 / 111)
    assert s["share_decel"] == pytest.approx(10 / 111) and s["share_standstill"] == pytest.approx(22 / 111)
    assert s["mean_accel_mps2"] == pytest.approx((19 * 0.5 + 0.25) / 20)
    assert s["mean_decel_mps2"] == pytest.approx((9 * 1.0 + 0.5) / 10)
    assert s["p95_accel_mps2"] == pytest.approx(0.5) and s["p95_decel_mps2"] == pytest.approx(1.0)
    distance = 100 + 600 + 50                                       # m
    assert s["rpa_mps2"] == pytest.approx(0.5 * 10 ** 2 / distance)  # integral of v a+ dt = v_max^2 / 2
    assert s["pke_mps2"] == pytest.approx(10 ** 2 / distance)
    # sum of v^3 over the 1 s samples: 0.125 (1 + ... + 20 cubed) + 59 x 1000 + (1 + ... + 10 cubed)
    aero = (0.125 * (20 * 21 / 2) ** 2 + 59 * 1000 + (10 * 11 / 2) ** 2) / distance
    assert s["aero_speed2_m2ps2"] == pytest.approx(aero)
    assert s["ki_per_km"] == pytest.approx(0.5 * (100 / distance) / aero * 1000)
    assert s["standstill_events"] == 2 and s["standstill_median_s"] == 11.0 and s["standstill_mean_s"] == 11.0
    assert set(DRIVING_KEYS) <= set(cycle_stats(make(v, dt=0.1)))


def test_elevation_keys_over_the_driven_distance():
    # 100 m at +5 %, then -2 % to the end of a 300 m drive
    grade = (np.array([0.0, 100.0, 100.001, 1000.0]), np.array([0.05, 0.05, -0.02, -0.02]))
    c = make([0] + [10] * 29 + [0], grade=grade)    # 290 m
    s = cycle_stats(c)
    assert s["elevation_max_m"] == pytest.approx(5.0, abs=1e-3)
    assert s["elevation_net_m"] == pytest.approx(5.0 - 0.02 * 190, abs=1e-3)
    assert s["total_climb_m"] == pytest.approx(5.0, abs=1e-3)
    assert s["min_grade"] == pytest.approx(-0.02) and s["max_grade"] == pytest.approx(0.05)


# ---------------------------------------------------------------------------
# the built-ins against the paper
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def stats():
    return {n: cycle_stats(load_cycle(n)) for n in ("reference", "best", "worst")}


@pytest.mark.parametrize("key", sorted(TABLE2))
def test_reference_reproduces_table2_within_3_percent(stats, key):
    assert stats["reference"][key] == pytest.approx(TABLE2[key], rel=0.03)


def test_reference_matches_the_validation_route_facts(stats):
    s = stats["reference"]
    assert s["distance_km"] == pytest.approx(10.43, abs=0.01)
    assert s["duration_s"] == pytest.approx(1548.3, abs=1.0)
    assert s["standstill_share"] == pytest.approx(0.13, abs=0.01)
    assert s["min_grade"] == pytest.approx(-0.048, abs=1e-4) and s["max_grade"] == pytest.approx(0.045, abs=1e-4)
    assert -4.0 <= s["elevation_min_m"] and s["elevation_max_m"] <= 8.0
    assert s["elevation_net_m"] == pytest.approx(-1.0, abs=0.05)
    assert s["total_climb_m"] == pytest.approx(60.0, rel=0.1)
    assert s["aux_mean_kw"] == pytest.approx(2.6, abs=0.01)
    assert s["aux_p5_kw"] == pytest.approx(0.3, abs=0.01) and s["aux_p95_kw"] == pytest.approx(7.7, abs=0.01)
    assert s["aux_max_kw"] == pytest.approx(9.0, abs=0.01)


#: The validation trace's driving statistics (validation-route-facts.md, "validation trace" column).
TRACE_DRIVING = {"mean_accel_mps2": 0.48, "mean_decel_mps2": 0.49, "p95_accel_mps2": 1.19, "p95_decel_mps2": 1.18,
                 "rpa_mps2": 0.145, "pke_mps2": 0.29, "aero_speed2_m2ps2": 101.0, "ki_per_km": 1.45,
                 "standstill_events": 19, "standstill_median_s": 5.0, "standstill_mean_s": 10.0}
TRACE_SHARES = {"share_accel": 0.33, "share_decel": 0.32, "share_cruise": 0.23, "share_standstill": 0.13}


@pytest.mark.parametrize("key", sorted(TRACE_DRIVING))
def test_reference_has_the_validation_traces_driving_statistics_within_10_percent(stats, key):
    assert stats["reference"][key] == pytest.approx(TRACE_DRIVING[key], rel=0.10)


@pytest.mark.parametrize("key", sorted(TRACE_SHARES))
def test_reference_has_the_validation_traces_time_shares_within_3_points(stats, key):
    assert stats["reference"][key] == pytest.approx(TRACE_SHARES[key], abs=0.03)


TABLE6 = {"best": dict(stops_per_km=0.85, mean_speed_kmh=31.2, extreme_grade=-0.15, accel=0.5),
          "worst": dict(stops_per_km=3.4, mean_speed_kmh=18.7, extreme_grade=0.15, accel=1.0)}


@pytest.mark.parametrize("name", ["best", "worst"])
def test_best_and_worst_match_table6(stats, name):
    s, t = stats[name], TABLE6[name]
    assert s["distance_km"] == pytest.approx(10.4, abs=0.01)
    assert s["stops_per_km"] == pytest.approx(t["stops_per_km"], rel=0.03)
    assert s["mean_speed_kmh"] == pytest.approx(t["mean_speed_kmh"], rel=0.005)
    assert s["max_accel_mps2"] == pytest.approx(t["accel"], rel=0.01)
    assert s["max_decel_mps2"] == pytest.approx(t["accel"], rel=0.01)
    extreme = s["min_grade"] if t["extreme_grade"] < 0 else s["max_grade"]
    assert extreme == pytest.approx(t["extreme_grade"], abs=1e-4)
    # the other direction stays gentle: the extreme is the steepest grade of the route
    assert max(abs(s["min_grade"]), abs(s["max_grade"])) == pytest.approx(0.15, abs=1e-4)


def test_worst_caps_every_other_acceleration_at_20_kmh():
    c = load_cycle("worst")
    v = c.speed_mps * 3.6
    episodes = stop_episodes(c.time_s, c.speed_mps)
    starts = [0] + [i1 for _, i1 in episodes[:-1]]
    peaks = [v[a:b[0] + 1].max() for a, b in zip(starts, episodes)]
    assert len(peaks) == 35
    assert all(p <= 20.0 + 0.01 for p in peaks[1::2])        # the 2nd, 4th, ... (file rounding 1e-4 m/s)
    assert all(p > 30.0 for p in peaks[0::2])                 # the others run up toward the 40 km/h limit


def test_builtin_files_regenerate_bit_for_bit(tmp_path):
    written = write_builtins(tmp_path)
    assert len(written) == 6
    for p in written:
        committed = repo_cycles_dir() / p.name
        assert committed.read_bytes() == p.read_bytes(), f"{p.name} differs from the committed cycles/{p.name}"
