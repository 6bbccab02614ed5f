"""The synthesizer: determinism, independence of its random streams, driving-style shape, and
stochastic missions whose realized statistics match the factor distributions they were drawn from."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ebus_mc.cycles.core import grade_at, pad_cycles, position_m
from ebus_mc.cycles.stats import cycle_stats, stop_episodes
from ebus_mc.cycles.synth import (PRESETS, MissionFactorError, MissionFactors, factors_from_mapping, synthesize,
                                  synthesize_batch)

SHORT = MissionFactors(route_length_km=2.0, elevation_band_m=None)


def same(a, b) -> bool:
    return (np.array_equal(a.time_s, b.time_s) and np.array_equal(a.speed_mps, b.speed_mps)
            and np.array_equal(a.grade, b.grade) and np.array_equal(a.aux_power_w, b.aux_power_w))


def test_deterministic_for_a_seed_and_different_across_seeds():
    a, b, c = synthesize(SHORT, 7), synthesize(SHORT, 7), synthesize(SHORT, 8)
    assert same(a, b)
    assert a.time_s.size != c.time_s.size or not np.array_equal(a.speed_mps, c.speed_mps)
    assert a.meta["stop_positions_m"] != c.meta["stop_positions_m"]
    assert a.meta["seed"] == 7 and a.meta["factors"]["route_length_km"] == 2.0


def test_random_streams_are_independent():
    base = synthesize(SHORT, 3)
    other_aux = synthesize(dataclasses.replace(SHORT, aux_mean_kw=4.0, aux_p95_kw=9.0, aux_max_kw=12.0), 3)
    assert np.array_equal(base.speed_mps, other_aux.speed_mps) and np.array_equal(base.grade, other_aux.grade)
    other_dwell = synthesize(dataclasses.replace(SHORT, dwell_mean_s=30.0), 3)
    assert np.array_equal(base.grade, other_dwell.grade)
    assert base.meta["stop_positions_m"] == other_dwell.meta["stop_positions_m"]
    assert other_dwell.duration_s > base.duration_s


def test_mirrored_hills_with_a_negative_max_grade():
    up = dataclasses.replace(PRESETS["worst"][0], net_rise_m=100.0)
    down = dataclasses.replace(PRESETS["best"][0], net_rise_m=-100.0)
    a, b = synthesize(up, 5), synthesize(down, 5)
    np.testing.assert_array_equal(a.grade, -b.grade)
    assert a.grade.max() == pytest.approx(0.15, abs=1e-4) and b.grade.min() == pytest.approx(-0.15, abs=1e-4)


def test_driving_style_shape_reference():
    c = synthesize(*PRESETS["reference"])
    f = PRESETS["reference"][0]
    a = np.diff(c.speed_mps) / np.diff(c.time_s)
    v_mid = 0.5 * (c.speed_mps[1:] + c.speed_mps[:-1])
    # a plateau of full acceleration longer than the smoothing window keeps the full level: with an
    # 11 W/kg budget the full level lasts up to 6 m/s (the fitted reference driver uses less power)
    strong = synthesize(dataclasses.replace(f, power_to_mass_w_per_kg=11.0), PRESETS["reference"][1])
    a_strong = np.diff(strong.speed_mps) / np.diff(strong.time_s)
    assert a_strong.max() == pytest.approx(f.accel_mps2, rel=1e-3)
    # accelerations fall with speed: at 36 km/h and above the power budget allows P/v - g f_r < 1.1 m/s2
    assert f.power_to_mass_w_per_kg <= 11.0
    assert a[v_mid > 10].max() < 1.1 < f.accel_mps2
    grade = grade_at(c, 0.5 * (position_m(c)[1:] + position_m(c)[:-1]))
    bound = f.power_to_mass_w_per_kg / np.maximum(v_mid, 1e-3) - 9.81 * (grade + 0.01)
    assert np.all(a[v_mid > 8] <= bound[v_mid > 8] + 0.05)
    # smooth enough to follow: jerk at most jerk_mps3, twice that where full throttle turns into full braking
    jerk = np.diff(a) / 0.1
    assert np.abs(jerk).max() <= 2 * f.jerk_mps3 + 1e-6
    assert np.percentile(np.abs(jerk), 99) <= f.jerk_mps3 + 1e-6
    assert c.speed_mps.min() == 0.0 and c.speed_mps[0] == 0.0 and c.speed_mps[-1] == 0.0


def test_stop_markers_start_each_dwell():
    c = synthesize(SHORT, 1)
    episodes = stop_episodes(c.time_s, c.speed_mps)
    assert np.flatnonzero(c.stop).tolist() == [i0 for i0, _ in episodes]
    assert len(episodes) == len(c.meta["stop_positions_m"])
    pos = np.concatenate([[0], np.cumsum(0.5 * (c.speed_mps[1:] + c.speed_mps[:-1]) * 0.1)])
    np.testing.assert_allclose(pos[[i0 for i0, _ in episodes]], c.meta["stop_positions_m"], atol=0.5)


def test_traffic_periodic_every_kth_acceleration():
    f = dataclasses.replace(SHORT, stops_per_km=6.0, traffic_level=1 / 3, traffic_pattern="periodic",
                            traffic_length_m=None, traffic_speed_kmh=15.0, slowdowns_per_km=0.0)
    c = synthesize(f, 2)
    assert c.meta["traffic_capped_stretches"] == [2, 5, 8, 11]  # every third acceleration


def test_target_mean_speed_and_infeasible_targets():
    c = synthesize(dataclasses.replace(SHORT, target_mean_speed_kmh=20.0), 4)
    assert cycle_stats(c)["mean_speed_kmh"] == pytest.approx(20.0, rel=2e-3)
    with pytest.raises(MissionFactorError, match=r"'target_mean_speed_kmh' = 60.0: too fast"):
        synthesize(dataclasses.replace(SHORT, target_mean_speed_kmh=60.0), 4)


@pytest.mark.parametrize("field, value, expected", [
    ("accel_mps2", -1.0, "0.05 to 5"), ("stops_per_km", 50.0, "0 to 20"), ("max_grade", 0.4, "-0.3 to 0.3"),
    ("traffic_pattern", "sometimes", "'random' or 'periodic'"), ("traffic_level", 1.5, "0 to 1"),
    ("aux_mean_kw", 8.0, "median"), ("dwell_mean_s", float("nan"), "finite"),
])
def test_factor_validation_names_factor_value_and_range(field, value, expected):
    with pytest.raises(MissionFactorError, match=rf"mission factor '{field}' = .*expected .*{expected}"):
        synthesize(dataclasses.replace(SHORT, **{field: value}), 0)


def test_infeasible_hills_are_reported_and_crowded_hills_made_lower():
    f = dataclasses.replace(SHORT, max_grade=0.01, net_rise_m=100.0)
    with pytest.raises(MissionFactorError, match=r"the net rise alone needs \d+ m of a 2000 m route"):
        synthesize(f, 0)
    crowded = synthesize(dataclasses.replace(SHORT, hills_per_km=3.0, hill_length_m=900.0), 0)
    assert crowded.meta["hills_scaled"] < 1.0
    assert crowded.grade.max() == pytest.approx(SHORT.max_grade, abs=1e-4)   # lower, not steeper or flatter


def test_factors_from_mapping_accepts_mission_prefix():
    f = factors_from_mapping({"mission.stops_per_km": np.float64(2.5), "dwell_mean_s": 20})
    assert f.stops_per_km == 2.5 and f.dwell_mean_s == 20
    with pytest.raises(MissionFactorError, match="unknown mission factor 'mission.nope'"):
        factors_from_mapping({"mission.nope": 1})


# ---------------------------------------------------------------------------
# stochastic missions
# ---------------------------------------------------------------------------

N_SAMPLES = 120


@pytest.fixture(scope="module")
def missions():
    """Factors drawn per sample from stated distributions, one cycle per sample (seed = base + i)."""
    rng = np.random.default_rng(12345)
    # dwell shape and power budget pinned (not the reference driver's): the checks below are of the mechanism
    rows = [dict(route_length_km=2.0, elevation_band_m=None, slowdowns_per_km=0.0, dwell_cv=0.5, dwell_min_s=3.0,
                 power_to_mass_w_per_kg=11.0, approach_speed_kmh=0.0,
                 stops_per_km=float(rng.uniform(1.0, 4.0)),
                 dwell_mean_s=float(rng.uniform(8.0, 30.0)),
                 traffic_level=float(rng.uniform(0.0, 1.0)),
                 accel_mps2=float(rng.uniform(0.6, 1.6)),
                 decel_mps2=float(rng.uniform(0.6, 2.0)),
                 max_grade=float(rng.uniform(0.0, 0.08)), net_rise_m=0.0)
            for _ in range(N_SAMPLES)]
    cycles = synthesize_batch(rows, base_seed=1000)
    return rows, cycles


def test_sample_cycles_reproducible_from_their_seed(missions):
    rows, cycles = missions
    for i in (0, 17, N_SAMPLES - 1):
        again = synthesize(factors_from_mapping(rows[i]), seed=1000 + i)
        assert same(again, cycles[i])


def test_realized_stops_per_km_match_the_drawn_factor(missions):
    rows, cycles = missions
    km = np.array([cycle_stats(c)["distance_km"] for c in cycles])
    stops = np.array([cycle_stats(c)["stops"] for c in cycles])
    want = np.array([r["stops_per_km"] for r in rows]) * km
    err = stops - want                              # unbiased rounding: mean 0, |err| < 1
    assert np.all(np.abs(err) < 1.0 + 1e-6)
    assert abs(err.mean()) < 3 * 0.5 / np.sqrt(N_SAMPLES)
    # and so the realized stops per km follow the drawn U(1, 4): mean 2.5, sd 0.866
    realized = stops / km
    assert realized.mean() == pytest.approx(2.5, abs=3 * 0.9 / np.sqrt(N_SAMPLES))
    assert realized.std() == pytest.approx(0.866, rel=0.2)


def test_realized_dwell_matches_its_distribution(missions):
    rows, cycles = missions
    ratios = []
    for r, c in zip(rows, cycles):
        ep = stop_episodes(c.time_s, c.speed_mps)[:-1]  # the terminus standstill is not a dwell
        ratios += [(c.time_s[i1] - c.time_s[i0]) / r["dwell_mean_s"] for i0, i1 in ep]
    ratios = np.array(ratios)
    assert ratios.size > 300
    # dwell = mean x ratio with E[ratio] = 1 and CV 0.5 (the rows' dwell_cv), up to the 0.1 s grid
    assert ratios.mean() == pytest.approx(1.0, abs=3 * 0.5 / np.sqrt(ratios.size) + 0.01)
    assert ratios.std() == pytest.approx(0.5, rel=0.15)
    assert ratios.min() >= 3.0 / 30.0 - 0.01          # never below dwell_min_s


def test_realized_style_traffic_and_grade_follow_each_sample(missions):
    rows, cycles = missions
    capped, total = 0, 0
    for r, c in zip(rows, cycles):
        s = cycle_stats(c)
        assert s["max_accel_mps2"] == pytest.approx(r["accel_mps2"], rel=0.01)
        assert s["max_decel_mps2"] == pytest.approx(r["decel_mps2"], rel=0.01)
        if r["max_grade"] > 0.005:
            assert s["max_grade"] == pytest.approx(r["max_grade"], rel=0.01)
        capped += len(c.meta["traffic_capped_stretches"])
        total += len(c.meta["stop_positions_m"])
        assert abs(s["elevation_net_m"]) < 0.05
    # each acceleration is capped with probability traffic_level ~ U(0, 1): half of them overall
    assert capped / total == pytest.approx(0.5, abs=0.06)


def test_batch_padding_gives_one_grid(missions):
    _, cycles = missions
    padded, valid = pad_cycles(cycles[:5])
    n = max(c.time_s.size for c in cycles[:5])
    assert valid.shape == (5, n)
    for c, p, m in zip(cycles[:5], padded, valid):
        assert m.sum() == c.time_s.size and np.all(p.speed_mps[~m] == 0.0)
        assert p.distance_m == pytest.approx(c.distance_m)


# ---------------------------------------------------------------------------
# the reference style: fitted to driving statistics, reproducibly
# ---------------------------------------------------------------------------

@pytest.mark.slow
def test_reference_style_is_what_the_recorded_fit_gives():
    """``fit_style()`` (statistics only, no energy model) reproduces the recorded reference factors."""
    from ebus_mc.cycles.synth.fit import STYLE_BOUNDS, fit_style, misfit

    result = fit_style()
    recorded = MissionFactors()
    for name in (*STYLE_BOUNDS, "dwell_mean_s"):
        assert getattr(recorded, name) == pytest.approx(getattr(result.factors, name), rel=1e-3, abs=1e-3), name
    assert recorded.target_mean_speed_kmh is None
    assert misfit(cycle_stats(synthesize(*PRESETS["reference"]))) == pytest.approx(result.misfit, rel=0.05)
