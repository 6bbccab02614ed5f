"""Cycle files: loading, validation messages, round trips, distance-based grade, built-in lookup."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ebus_mc.cycles.core import CycleError, elevation_at, pad_cycles, position_m, resample
from ebus_mc.cycles.io import list_cycles, load_cycle, load_grade_file, save_cycle
from ebus_mc.cycles.stats import cycle_stats

# ../shared/cycles/README.md: duration (s) and distance (km) of each public file
SHARED_TABLE = {
    "CYC_MANHATTAN.csv": (1089, 3.32), "CYC_NewYorkBus.csv": (600, 0.99), "CYC_OCC.csv": (1909, 10.53),
    "CYC_CBDBUS.csv": (574, 3.23), "CYC_ARTERIAL.csv": (291, 3.22), "CYC_COMMUTER.csv": (329, 6.44),
    "CYC_BUSRTE.csv": (1289, 2.60), "VECTO_Urban_13m.csv": (8131, 39.55),
}


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def good_rows(n: int = 6) -> list[str]:
    return [f"{i},{[0, 5, 10, 10, 5, 0][i % 6]}" for i in range(n)]


# ---------------------------------------------------------------------------
# built-ins
# ---------------------------------------------------------------------------

def test_builtins_are_listed_and_marked_synthesized():
    names = list_cycles()
    assert {"reference", "best", "worst"} <= set(names)
    assert not any(n.endswith(".grade") for n in names)
    for n in ("reference", "best", "worst"):
        c = load_cycle(n)
        assert c.name == n and c.synthesized
        assert f"--preset {n}" in c.source
        assert c.aux_power_w is not None and c.stop is not None
        assert "distance-based grade file" in c.meta["grade_source"]


def test_unknown_builtin_names_the_alternatives():
    with pytest.raises(CycleError, match=r"cycle 'nosuch'.*built-ins: .*reference"):
        load_cycle("nosuch")
    with pytest.raises(CycleError, match="not found"):
        load_cycle("some/where/missing.csv")


def test_env_var_adds_a_cycles_folder(tmp_path, monkeypatch):
    write(tmp_path / "mine.csv", "time_s,speed_kmh\n" + "\n".join(good_rows()) + "\n")
    monkeypatch.setenv("EBUS_MC_CYCLES_DIR", str(tmp_path))
    assert list_cycles()["mine"] == tmp_path / "mine.csv"
    assert load_cycle("mine").distance_m > 0


# ---------------------------------------------------------------------------
# public cycles
# ---------------------------------------------------------------------------

def test_every_shared_cycle_loads(shared_cycles):
    files = sorted(shared_cycles.glob("*.csv"))
    assert files
    for f in files:
        c = load_cycle(f)
        s = cycle_stats(c)
        assert c.time_s[0] == 0 and np.all(np.diff(c.time_s) > 0), f.name
        if f.name in SHARED_TABLE:
            dur, km = SHARED_TABLE[f.name]
            assert abs(s["duration_s"] - dur) <= 1.0, f.name
            assert s["distance_km"] == pytest.approx(km, abs=0.01), f.name
    vecto = cycle_stats(load_cycle(shared_cycles / "VECTO_Urban_13m.csv"))
    # README: grade -7.5 % to +8.9 %, net zero
    assert vecto["min_grade"] == pytest.approx(-0.075, abs=0.002)
    assert vecto["max_grade"] == pytest.approx(0.089, abs=0.001)
    assert abs(vecto["elevation_net_m"]) < 1.0
    # README: Denver 16th Street Mall, 28 stops
    assert cycle_stats(load_cycle(shared_cycles / "CYC_BUSRTE.csv"))["stops"] == 28


# ---------------------------------------------------------------------------
# validation: one clear error per problem, naming file, column, row and value
# ---------------------------------------------------------------------------

BAD = {
    # name: (file text, column, row, value text)
    "duplicate_time": ("time_s,speed_kmh\n0,0\n1,5\n1,6\n2,0\n", "time_s", 3, "1 after 1"),
    "decreasing_time": ("time_s,speed_kmh\n0,0\n2,5\n1,6\n3,0\n", "time_s", 3, "1 after 2"),
    "nan_speed": ("time_s,speed_kmh\n0,0\n1,NaN\n2,0\n", "speed_kmh", 2, "'NaN'"),
    "empty_speed": ("time_s,speed_kmh\n0,0\n1,\n2,0\n", "speed_kmh", 2, "''"),
    "text_in_time": ("time_s,speed_kmh\n0,0\n1,3\nabc,0\n", "time_s", 3, "'abc'"),
    "negative_speed": ("time_s,speed_mps\n0,0\n1,-0.5\n2,0\n", "speed_mps", 2, "-0.5"),
    "acceleration": ("time_s,speed_kmh\n0,0\n1,20\n2,20\n", "speed_kmh", 2, "20 after 0"),
    "deceleration": ("time_s,speed_mps\n0,6\n1,0\n", "speed_mps", 2, "0 after 6"),
    "grade_pct": ("time_s,speed_kmh,grade_pct\n0,0,0\n1,3,35\n2,0,0\n", "grade_pct", 2, "35 %"),
    "grade": ("time_s,speed_kmh,grade\n0,0,0\n1,3,0\n2,3,-0.31\n3,0,0\n", "grade", 3, "-0.31"),
    "negative_aux": ("time_s,speed_kmh,aux_power_kw\n0,0,1\n1,3,-2\n2,0,1\n", "aux_power_kw", 2, "-2"),
    "bad_stop": ("time_s,speed_kmh,stop\n0,0,0\n1,3,maybe\n2,0,1\n", "stop", 2, "'maybe'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_values_name_file_column_row_value(tmp_path, case):
    text, column, row, value = BAD[case]
    f = write(tmp_path / f"{case}.csv", "# a comment line\n" + text)
    with pytest.raises(CycleError) as e:
        load_cycle(f)
    msg = str(e.value)
    assert str(f) in msg
    assert f"column '{column}'" in msg
    # one comment line + header: data row r is file line r + 2
    assert f"row {row} (line {row + 2})" in msg
    assert value in msg


def test_elevation_jump_is_a_grade_beyond_30_percent(tmp_path):
    rows = "\n".join(f"{i},{4 if 0 < i < 20 else 0},{0 if i < 10 else 20}" for i in range(21))
    f = write(tmp_path / "jump.csv", "time_s,speed_mps,elevation_m\n" + rows + "\n")
    with pytest.raises(CycleError, match=r"jump\.csv, column 'elevation_m': row 1[01] \(line 1[12]\): elevation "
                                         r"\S+ m near position \S+ m gives a grade of \S+ %.*beyond \+-30 %"):
        load_cycle(f)


@pytest.mark.parametrize("header, problem", [
    ("speed_kmh\n5\n6", r"missing column: needs 'time_s'"),
    ("time_s,velocity\n0,1\n1,2", r"missing column: needs one of 'speed_kmh', 'speed_mps'.*found: time_s, velocity"),
    ("time_s,speed_kmh,speed_mps\n0,0,0\n1,1,0.3", r"column 'speed_mps': ambiguous columns: both 'speed_kmh' and 'speed_mps'"),
    ("time_s,speed_kmh,grade,grade_pct\n0,0,0,0\n1,1,0,0", r"column 'grade_pct': ambiguous columns: both 'grade' and 'grade_pct'"),
    ("time_s,speed_kmh,grade,elevation_m\n0,0,0,0\n1,1,0,0", r"ambiguous columns: both 'grade' and 'elevation_m'"),
    ("time_s,speed_kmh,aux_power_kw,aux_power_w\n0,0,1,1\n1,1,1,1", r"ambiguous columns: both 'aux_power_kw' and 'aux_power_w'"),
    ("time_s,speed_kmh,speed_kmh\n0,0,0\n1,1,1", r"column 'speed_kmh.*"),
    ("time_s,speed_kmh\n", r"no data rows"),
    ("distance_m,grade\n0,0\n100,0.01", r"distance-based grade file"),
])
def test_missing_and_ambiguous_columns(tmp_path, header, problem):
    f = write(tmp_path / "cols.csv", header + "\n")
    with pytest.raises(CycleError, match=problem) as e:
        load_cycle(f)
    assert str(f) in str(e.value)


def test_unknown_suffix(tmp_path):
    f = write(tmp_path / "c.txt", "time_s,speed_kmh\n0,0\n1,1\n")
    with pytest.raises(CycleError, match="unknown file type"):
        load_cycle(f)


# ---------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_save_load_round_trip(tmp_path, suffix):
    c = load_cycle("reference")
    files = save_cycle(c, tmp_path / f"ref{suffix}")
    assert [p.name for p in files] == [f"ref{suffix}", f"ref.grade{suffix}"]
    back = load_cycle(files[0])
    tol = 1e-4 if suffix == ".csv" else 0
    np.testing.assert_allclose(back.time_s, c.time_s, atol=1e-9)
    np.testing.assert_allclose(back.speed_mps, c.speed_mps, atol=tol)
    np.testing.assert_allclose(back.aux_power_w, c.aux_power_w, atol=1e-1 if tol else 0)
    np.testing.assert_array_equal(back.stop, c.stop)
    np.testing.assert_allclose(back.grade_distance_m, c.grade_distance_m, atol=1e-3)
    np.testing.assert_allclose(back.grade, c.grade, atol=1e-6)
    assert back.synthesized and back.name == "reference" and back.source == c.source
    assert back.meta["factors"] == c.meta["factors"]


def test_inline_grade_single_file(tmp_path):
    c = load_cycle("worst")
    save_cycle(c, tmp_path / "w.csv", grade="inline")
    assert not (tmp_path / "w.grade.csv").exists()
    back = load_cycle(tmp_path / "w.csv")
    assert "distance_m" in back.meta["grade_source"]
    s0, s1 = cycle_stats(c), cycle_stats(back)
    assert s1["elevation_net_m"] == pytest.approx(s0["elevation_net_m"], abs=0.5)
    assert s1["max_grade"] == pytest.approx(s0["max_grade"], abs=0.002)


# ---------------------------------------------------------------------------
# grade by position
# ---------------------------------------------------------------------------

HILL = "distance_m,elevation_m\n0,0\n500,0\n550,5\n600,10\n2000,10\n"


def constant_speed_file(path: Path, speed_kmh: float, seconds: int) -> Path:
    """Ramp up over 3 s, hold, ramp down over 3 s (every step within the 5 m/s2 limit)."""
    ramp = [speed_kmh / 3, 2 * speed_kmh / 3]
    speeds = [0.0] + ramp + [speed_kmh] * (seconds - 5) + ramp[::-1] + [0.0]
    rows = [f"{t},{v:.4f}" for t, v in enumerate(speeds)]
    return write(path, "time_s,speed_kmh\n" + "\n".join(rows) + "\n")


def test_distance_based_grade_is_met_at_its_position_when_the_bus_is_slowed(tmp_path):
    grade_file = write(tmp_path / "hill.csv", HILL)
    fast = load_cycle(constant_speed_file(tmp_path / "fast.csv", 36.0, 150), grade_path=grade_file)  # 10 m/s
    slow = load_cycle(constant_speed_file(tmp_path / "slow.csv", 18.0, 300), grade_path=grade_file)  # 5 m/s
    for c in (fast, slow):
        x = np.array([400.0, 520.0, 580.0, 700.0])
        np.testing.assert_allclose(elevation_at(c, x), [0.0, 2.0, 8.0, 10.0], atol=0.15)
    # in time, the slowed bus meets the hill top (600 m) about twice as late: 61.5 s vs 121.5 s
    t_top_fast = np.interp(600.0, position_m(fast), fast.time_s)
    t_top_slow = np.interp(600.0, position_m(slow), slow.time_s)
    assert t_top_fast == pytest.approx(61.5, abs=0.01) and t_top_slow == pytest.approx(121.5, abs=0.01)


def test_sidecar_is_found_and_must_cover_the_route(tmp_path):
    constant_speed_file(tmp_path / "route.csv", 36.0, 150)
    write(tmp_path / "route.grade.csv", HILL)
    c = load_cycle(tmp_path / "route.csv")
    assert elevation_at(c, 700.0) == pytest.approx(10.0, abs=0.15)
    write(tmp_path / "short.csv", HILL.replace("2000,10", "700,10"))
    with pytest.raises(CycleError, match=r"short\.csv, column 'distance_m': covers 0-700 m but cycle file .*route\.csv drives 1470 m"):
        load_cycle(tmp_path / "route.csv", grade_path=tmp_path / "short.csv")


def test_time_based_grade_maps_to_commanded_position(tmp_path):
    # 0, 4, 8 m/s, then 10 m/s; grade 0.05 from t = 50 s on, i.e. from x = 2 + 6 + 9 + 10 (50 - 3) = 487 m
    speeds = [0, 4, 8] + [10] * 97
    rows = [f"{t},{v},{0.05 if t >= 50 else 0.0}" for t, v in enumerate(speeds)]
    c = load_cycle(write(tmp_path / "g.csv", "time_s,speed_mps,grade\n" + "\n".join(rows) + "\n"))
    x = c.grade_distance_m[np.argmax(c.grade > 0.01)]
    assert x == pytest.approx(487.0, abs=0.01)


def test_inline_distance_column_overrides_integrated_position(tmp_path):
    # the odometer says the rows are 20 m apart although the speed integrates to 10 m
    rows = ["0,0,0,0"] + [f"{t},4,{20 * t},{0.04 if 20 * t >= 1000 else 0}" for t in range(1, 100)]
    c = load_cycle(write(tmp_path / "odo.csv", "time_s,speed_mps,distance_m,grade\n" + "\n".join(rows) + "\n"))
    assert c.grade_distance_m[np.argmax(c.grade > 0.01)] == pytest.approx(1000.0)


def test_grade_file_validation(tmp_path):
    with pytest.raises(CycleError, match=r"g1\.csv, column 'distance_m': row 3 \(line 4\): value 100 after 100"):
        load_grade_file(write(tmp_path / "g1.csv", "distance_m,grade\n0,0\n100,0\n100,0.01\n"))
    with pytest.raises(CycleError, match=r"g2\.csv, column 'grade_pct': row 2 \(line 3\): value -31 %"):
        load_grade_file(write(tmp_path / "g2.csv", "distance_m,grade_pct\n0,0\n100,-31\n"))
    x, g = load_grade_file(write(tmp_path / "g3.csv", "distance_m,grade_pct\n100,2\n200,4\n"))
    np.testing.assert_allclose(x, [0, 100, 200])  # held back to the start
    np.testing.assert_allclose(g, [0.02, 0.02, 0.04])


# ---------------------------------------------------------------------------
# resampling and padding for batches
# ---------------------------------------------------------------------------

def test_resample_and_pad(tmp_path):
    a = load_cycle(constant_speed_file(tmp_path / "a.csv", 36.0, 100))
    b = load_cycle(constant_speed_file(tmp_path / "b.csv", 18.0, 40))
    a2, b2 = resample(a, 0.5), resample(b, 0.5)
    assert a2.time_s.size == 201 and a2.distance_m == pytest.approx(a.distance_m, rel=1e-9)
    padded, valid = pad_cycles([a2, b2])
    assert all(np.array_equal(p.time_s, padded[0].time_s) for p in padded)
    assert valid.shape == (2, 201) and valid[0].all() and valid[1].sum() == 81
    assert np.all(padded[1].speed_mps[81:] == 0.0)
    assert padded[1].distance_m == pytest.approx(b.distance_m)
    with pytest.raises(CycleError, match="common uniform step"):
        pad_cycles([a, b2])


def test_cycle_summary_agrees_with_load_cycle_without_pandas(tmp_path):
    """`cycles list` reads each built-in CSV line by line: the same duration and distance as load_cycle."""
    from ebus_mc.cycles.io import cycle_summary, list_cycles

    for name, path in list_cycles().items():
        s, c = cycle_summary(path), load_cycle(path)
        assert s["duration_s"] == pytest.approx(c.duration_s, rel=1e-12)
        assert s["distance_km"] == pytest.approx(c.distance_m / 1e3, rel=1e-9)
        assert s["synthesized"] == c.synthesized
    bad = tmp_path / "bad.csv"
    bad.write_text("# name: bad\ntime_s,speed_kmh\n0,0\n1,x\n")
    with pytest.raises(CycleError, match=r"bad\.csv, line 4: time_s or speed_kmh is not a number"):
        cycle_summary(bad)
