"""`ebus-mc cycles list|show|stats|synth` through typer's CliRunner on ebus_mc.cli.app."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from ebus_mc.cli import app
from ebus_mc.cycles.io import load_cycle, repo_cycles_dir
from ebus_mc.cycles.stats import TABLE2_KEYS, cycle_stats

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, ["cycles", *args])


def test_list_shows_the_builtins():
    r = invoke("list")
    assert r.exit_code == 0, r.output
    for name in ("reference", "best", "worst"):
        assert name in r.output
    rows = json.loads(invoke("list", "--json").output)
    ref = next(row for row in rows if row["name"] == "reference")
    assert ref["synthesized"] is True and ref["distance_km"] == pytest.approx(10.43, abs=0.01)


def test_stats_json_has_the_table2_keys():
    r = invoke("stats", "reference", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert set(TABLE2_KEYS) <= set(d)
    assert d["stops"] == 18 and d["duration_s"] == pytest.approx(1548, rel=0.03)
    text = invoke("stats", "worst")
    assert text.exit_code == 0 and "stops_per_km" in text.output and "(synthesized)" in text.output


def test_stats_of_a_bad_file_is_one_clear_error(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("time_s,speed_kmh\n0,0\n1,-3\n")
    r = invoke("stats", str(f))
    assert r.exit_code == 2
    assert "bad.csv" in r.output and "speed_kmh" in r.output and "row 2" in r.output and "-3" in r.output
    assert "Traceback" not in r.output


def test_show_writes_a_png(tmp_path):
    out = tmp_path / "fig11.png"
    r = invoke("show", "best", "--out", str(out))
    assert r.exit_code == 0, r.output
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_synth_preset_reproduces_the_committed_file(tmp_path):
    out = tmp_path / "reference.csv"
    r = invoke("synth", "--preset", "reference", "--seed", "11", "--out", str(out))
    assert r.exit_code == 0, r.output
    assert out.read_bytes() == (repo_cycles_dir() / "reference.csv").read_bytes()
    assert (tmp_path / "reference.grade.csv").read_bytes() == (repo_cycles_dir() / "reference.grade.csv").read_bytes()


@pytest.mark.parametrize("name", ["reference", "best", "worst"])
def test_each_builtin_regenerates_bit_for_bit_from_its_recorded_command(tmp_path, name):
    import shlex

    committed = load_cycle(name)
    args = shlex.split(committed.source)
    assert args[:3] == ["ebus-mc", "cycles", "synth"] and "--seed" in args
    out = tmp_path / f"{name}.csv"
    args[args.index("--out") + 1] = str(out)
    r = invoke(*args[2:])
    assert r.exit_code == 0, r.output
    assert out.read_bytes() == (repo_cycles_dir() / f"{name}.csv").read_bytes()
    assert (tmp_path / f"{name}.grade.csv").read_bytes() == (repo_cycles_dir() / f"{name}.grade.csv").read_bytes()


def test_stats_json_has_the_driving_statistics():
    d = json.loads(invoke("stats", "reference", "--json").output)
    for key in ("share_accel", "share_decel", "share_cruise", "share_standstill", "mean_accel_mps2",
                "mean_decel_mps2", "rpa_mps2", "pke_mps2", "ki_per_km"):
        assert isinstance(d[key], float) and d[key] > 0


def test_synth_with_factors(tmp_path):
    out = tmp_path / "m.parquet"
    r = invoke("synth", "--seed", "5", "--route-length-km", "3", "--stops-per-km", "3", "--set",
               "traffic_pattern=periodic", "--set", "traffic_level=0.5", "--set", "elevation_band_m=none",
               "--out", str(out))
    assert r.exit_code == 0, r.output
    c = load_cycle(out)
    s = cycle_stats(c)
    assert s["distance_km"] == pytest.approx(3.0, abs=0.01) and s["stops"] == 9
    assert c.meta["factors"]["traffic_pattern"] == "periodic" and "--set traffic_level=0.5" in c.source
    bad = invoke("synth", "--set", "accel_mps2=9", "--out", str(tmp_path / "x.csv"))
    assert bad.exit_code == 2 and "mission factor 'accel_mps2' = 9" in bad.output
