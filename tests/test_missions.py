"""Measured missions (cycles/missions/): the ZTBus reader, its checks, the smoothing options, the file."""

from pathlib import Path

import numpy as np
import pytest

from ebus_mc.cycles.core import CycleError
from ebus_mc.cycles.io import load_cycle
from ebus_mc.cycles.missions import (MissionOptions, elevation_profile, load_mission, mission_summary,
                                     save_mission)

ZTBUS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ztbus"
MISSION = ZTBUS / "B183_2021-07-26_03-53-27_2021-07-26_07-18-47.csv"
HEADER = ["time_unix", "electric_powerDemand", "gnss_altitude", "itcs_numberOfPassengers", "odometry_vehicleSpeed",
          "status_doorIsOpen", "status_gridIsAvailable", "temperature_ambient", "itcs_stopName"]


def _write(path, t, v, *, altitude=None, pax=None, door=None, power=None, drop=None, text=None):
    n = len(t)
    altitude = np.full(n, 400.0) if altitude is None else altitude
    pax = np.full(n, np.nan) if pax is None else pax
    door = np.zeros(n) if door is None else door
    power = 1000.0 * np.asarray(v) + 3000.0 if power is None else power
    cols = [c for c in HEADER if c != drop]
    lines = [",".join(cols)]
    for i in range(n):
        row = {"time_unix": f"{t[i]:.3f}", "electric_powerDemand": f"{power[i]:g}",
               "gnss_altitude": "NaN" if np.isnan(altitude[i]) else f"{altitude[i]:g}",
               "itcs_numberOfPassengers": "NaN" if np.isnan(pax[i]) else f"{pax[i]:g}",
               "odometry_vehicleSpeed": f"{v[i]:g}", "status_doorIsOpen": f"{door[i]:g}",
               "status_gridIsAvailable": "1", "temperature_ambient": "293.15", "itcs_stopName": "-"}
        if text and i == text[0]:
            row[text[1]] = text[2]
        lines.append(",".join(row[c] for c in cols))
    path.write_text("\n".join(lines) + "\n")
    return path


def _trip(n=121, dt=1.0):
    t = 1.6e9 + dt * np.arange(n)
    v = np.clip(np.minimum(np.arange(n) * dt * 1.0, (n - 1 - np.arange(n)) * dt * 1.0), 0.0, 10.0)
    return t, v


def test_channels_passengers_held_between_stop_events_and_altitude_gaps_filled(tmp_path):
    t, v = _trip()
    pax = np.full(t.size, np.nan)
    pax[0], pax[60] = 5, 12
    door = np.zeros(t.size)
    door[[0, 1, 120]] = 1
    alt = 400.0 + 0.02 * np.concatenate([[0.0], np.cumsum(v[1:])])   # a steady 2 % climb
    alt[30:40] = np.nan
    c = load_mission(_write(tmp_path / "m.csv", t, v, altitude=alt, pax=pax, door=door))
    ch = c.channels
    assert np.all(ch["passengers"][:60] == 5) and np.all(ch["passengers"][60:] == 12)
    assert ch["ambient_temperature_c"] == pytest.approx(np.full(t.size, 20.0))
    assert c.stop.sum() == 2                      # doors opening at standstill: at the start and at the end
    moving = (c.grade_distance_m > 150) & (c.grade_distance_m < c.distance_m - 150)
    assert np.allclose(c.grade[moving], 0.02, atol=1e-3)   # the climb survives the gap and the smoothing
    s = mission_summary(c)
    assert s["measured_energy_kwh"] == pytest.approx(np.trapezoid(1000.0 * v + 3000.0, t - t[0]) / 3.6e6)


@pytest.mark.parametrize("case, expect", [
    ("missing", "column 'gnss_altitude': missing column"),
    ("nan_speed", "column 'odometry_vehicleSpeed': row 11 (line 12): value 'NaN' is not a finite number"),
    ("backwards", "column 'time_unix': row 21 (line 22): value 1600000018 does not increase"),
    ("negative", "column 'odometry_vehicleSpeed': row 6 (line 7): value -3 m/s is negative"),
])
def test_bad_mission_file_names_file_column_row_and_value(tmp_path, case, expect):
    t, v = _trip()
    kw = {}
    if case == "missing":
        kw["drop"] = "gnss_altitude"
    elif case == "nan_speed":
        kw["text"] = (10, "odometry_vehicleSpeed", "NaN")
    elif case == "backwards":
        t = t.copy()
        t[20] = t[18]
    else:
        v = v.copy()
        v[5] = -3.0
    path = _write(tmp_path / "bad.csv", t, v, **kw)
    with pytest.raises(CycleError) as e:
        load_mission(path)
    msg = str(e.value)
    assert str(path) in msg and expect in msg and "\n" not in msg


def test_a_10hz_spike_needs_the_documented_option_and_passes_with_it(tmp_path):
    t, v = _trip(n=1201, dt=0.1)
    v = v.copy()
    v[600] += 0.5                                 # one 10 Hz sample 0.5 m/s high: 5 m/s2 in and out
    path = _write(tmp_path / "spike.csv", t, v)
    with pytest.raises(CycleError, match="--resample-s .* or --speed-smoothing-s"):
        load_mission(path, options=MissionOptions())
    c = load_mission(path, options=MissionOptions(resample_s=1.0))
    assert np.max(np.abs(np.diff(c.speed_mps))) < 1.6     # the 1 m/s2 ramps, the spike averaged away
    assert c.distance_m == pytest.approx(np.trapezoid(v, t), rel=1e-3)
    c = load_mission(path, options=MissionOptions(speed_smoothing_s=1.0))
    assert np.max(np.abs(np.diff(c.speed_mps) / 0.1)) < 5.0


def test_synthetic_cycles_keep_the_strict_check_and_name_the_option(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("time_s,speed_mps\n0,0\n1,0\n1.1,0.6\n2,0.6\n")
    with pytest.raises(CycleError, match="--resample-s or --speed-smoothing-s"):
        load_cycle(path)


def test_elevation_window_smooths_noise_but_keeps_a_hill():
    rng = np.random.default_rng(0)
    d = np.linspace(0.0, 4000.0, 4001)
    hill = 20.0 * np.sin(np.pi * d / 4000.0)
    x, e = elevation_profile(d, hill + rng.normal(0.0, 2.0, d.size), window_m=200.0)
    assert np.max(np.abs(e - np.interp(x, d, hill))[40:-40]) < 1.0
    slope = np.diff(e) / np.diff(x)
    true = np.interp(0.5 * (x[1:] + x[:-1]), d, np.gradient(hill, d))
    assert np.sqrt(np.mean((slope - true)[40:-40] ** 2)) < 0.008   # 2 m of GNSS scatter would be 40 % at 5 m


def test_mission_file_round_trip(tmp_path):
    t, v = _trip()
    c = load_mission(_write(tmp_path / "m.csv", t, v))
    d = load_mission(save_mission(c, tmp_path / "m.parquet"))
    np.testing.assert_array_equal(d.speed_mps, c.speed_mps)
    np.testing.assert_array_equal(d.grade, c.grade)
    for k in c.channels:
        np.testing.assert_array_equal(d.channels[k], c.channels[k])


@pytest.mark.skipif(not MISSION.is_file(), reason="../shared/data/ztbus not available")
def test_real_ztbus_mission_reproduces_the_measured_figures():
    c = load_mission(MISSION)
    s = mission_summary(c)
    # the data README's trapezoidal figures of this file
    assert s["distance_km"] == pytest.approx(48.27, abs=0.01)
    assert s["measured_energy_kwh"] == pytest.approx(59.33, abs=0.01)
    assert s["measured_positive_kwh"] == pytest.approx(83.6, abs=0.05)
    assert s["measured_recuperated_kwh"] == pytest.approx(24.3, abs=0.05)
    assert s["measured_kwh_per_km"] == pytest.approx(1.229, abs=0.001)
    temp = c.channels["ambient_temperature_c"]    # the file: 291.15 to 296.15 K
    assert temp.min() == pytest.approx(18.0) and temp.max() == pytest.approx(23.0)


def test_cli_missions_import_and_errors(tmp_path):
    import json

    from typer.testing import CliRunner

    from ebus_mc.cli import app

    t, v = _trip()
    src = _write(tmp_path / "m.csv", t, v)
    runner = CliRunner()
    r = runner.invoke(app, ["missions", "import", str(src), "--format", "ztbus", "--out", str(tmp_path / "m.pq"),
                            "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["distance_km"] == pytest.approx(load_mission(src).distance_m / 1000.0)
    assert load_mission(tmp_path / "m.pq").channels["passengers"].shape == t.shape
    bad = _write(tmp_path / "bad.csv", t, v, drop="electric_powerDemand")
    r = runner.invoke(app, ["missions", "import", str(bad), "--out", str(tmp_path / "x.pq")])
    assert r.exit_code == 2 and "column 'electric_powerDemand'" in r.output and r.output.count("\n") == 1
    r = runner.invoke(app, ["simulate", "--vehicle", "no-such-bus"])
    assert r.exit_code == 2 and "no-such-bus" in r.output


def test_pass_mean_altitude_averages_repeated_passes_not_the_grade():
    """A 2 km out-and-back route driven 4 times (8 passes over every point) with independent GNSS altitude
    errors: averaging each ground cell over its passes shrinks the error about sqrt(8)-fold while a hill's
    shape, which every pass shares, survives; no position, or no altitude in a cell, gives NaN."""
    from ebus_mc.cycles.missions import pass_mean_altitude

    rng = np.random.default_rng(1)
    s_one = np.linspace(0.0, 2000.0, 401)                         # 5 m steps along the road
    s = np.concatenate([s_one, s_one[::-1]] * 4)                  # out and back, 4 times
    true = 15.0 * np.sin(np.pi * s / 2000.0) ** 2 + 400.0
    measured = true + rng.normal(0.0, 3.0, s.size)
    lat = np.full(s.size, 0.82)                                   # ~47 deg N, the road runs east
    lon = 0.15 + s / (6.371e6 * np.cos(0.82))
    averaged = pass_mean_altitude(lat, lon, measured, cell_m=10.0)
    raw_err, avg_err = np.std(measured - true), np.std(averaged - true)
    assert avg_err < 0.5 * raw_err and avg_err < 1.5
    assert np.allclose(np.interp(1000.0, s_one, averaged[:401]), 415.0, atol=1.5)  # the hill top stays
    lat_missing = lat.copy()
    lat_missing[0] = np.nan
    assert np.isnan(pass_mean_altitude(lat_missing, lon, measured, 10.0)[0])
    alt_missing = measured.copy()
    alt_missing[:] = np.nan
    assert np.isnan(pass_mean_altitude(lat, lon, alt_missing, 10.0)).all()


def test_elevation_cell_option_needs_positions(tmp_path):
    t, v = _trip()
    path = _write(tmp_path / "m.csv", t, v)
    with pytest.raises(CycleError, match=r"gnss_latitude.*elevation_cell_m = 25 m \(--elevation-cell-m\)"):
        load_mission(path, "ztbus", MissionOptions(elevation_cell_m=25.0))
    with pytest.raises(CycleError, match="elevation_cell_m"):
        MissionOptions(elevation_cell_m=-1.0)
    assert load_mission(path, "ztbus").distance_m > 0  # off by default: positions not needed


@pytest.mark.skipif(not MISSION.is_file(), reason="../shared/data/ztbus not available")
def test_real_mission_pass_averaging_lowers_the_gnss_climb():
    """On the real mission (route 83, about 6 one-way trips) averaging the passes removes part of the climb
    that GNSS scatter adds (measured: 663 m -> 528 m at the default 200 m window with 25 m cells)."""
    def climb(cyc):
        h = cyc.channels["elevation_m"]
        d = np.diff(h)
        return float(d[d > 0].sum())

    plain = load_mission(MISSION, "ztbus")
    averaged = load_mission(MISSION, "ztbus", MissionOptions(elevation_cell_m=25.0))
    assert averaged.distance_m == pytest.approx(plain.distance_m)
    assert climb(averaged) < 0.9 * climb(plain)
