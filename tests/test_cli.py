"""The command line: promised JSON keys, clean errors, a small sweep end to end."""

import json
import os

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ebus_mc.cli import SIMULATE_KEYS, app

runner = CliRunner()


@pytest.fixture(scope="module")
def short_cycle_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("cyc") / "short.csv"
    t = np.arange(0.0, 90.0, 1.0)
    v = np.interp(t, [0, 15, 50, 65, 90], [0, 40, 40, 0, 0])
    pd.DataFrame({"time_s": t, "speed_kmh": v, "grade_pct": np.where(t > 30, 2.0, 0.0)}).to_csv(path, index=False)
    return path


def test_simulate_json_has_promised_keys(short_cycle_csv, tmp_path):
    trace = tmp_path / "tr.parquet"
    res = runner.invoke(app, ["simulate", "--cycle", str(short_cycle_csv), "--json", "--trace-out", str(trace)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    for k in SIMULATE_KEYS:
        assert k in out and np.isfinite(out[k])
    cyc = pd.read_csv(short_cycle_csv)
    commanded_km = np.trapezoid(cyc.speed_kmh / 3.6, cyc.time_s) / 1000.0
    assert out["distance_km"] == pytest.approx(commanded_km, rel=0.01)  # it followed the command
    tr = pd.read_parquet(trace)
    assert {"time_s", "speed_kmh", "battery_power_kw", "soc", "motor_torque_nm"} <= set(tr.columns)


def test_simulate_readable_summary_labels_synthesized_cycle():
    res = runner.invoke(app, ["simulate", "--cycle", "best"])
    assert res.exit_code == 0, res.output
    assert "SYNTHESIZED" in res.output and "kWh/km" in res.output


def test_simulate_set_override_changes_energy(short_cycle_csv):
    base = json.loads(runner.invoke(app, ["simulate", "--cycle", str(short_cycle_csv), "--json"]).stdout)
    heavy = json.loads(runner.invoke(app, ["simulate", "--cycle", str(short_cycle_csv), "--json",
                                           "--set", "vehicle.mass_kg=18000"]).stdout)
    assert heavy["energy_per_km_kwh"] > 1.1 * base["energy_per_km_kwh"]


@pytest.mark.parametrize("args, words", [
    (["--set", "motor.nonsense=1"], ["unknown parameter", "motor.nonsense"]),
    (["--set", "vehicle.mass_kg=-5"], ["vehicle.mass_kg", "> 0"]),
    (["--set", "vehicle.mass_kg"], ["NAME=VALUE"]),
    (["--integrator", "euler"], ["euler"]),
])
def test_simulate_bad_options_get_clear_errors(short_cycle_csv, args, words):
    res = runner.invoke(app, ["simulate", "--cycle", str(short_cycle_csv), *args])
    assert res.exit_code == 2
    for w in words:
        assert w in res.output


def test_simulate_bad_cycle_file_names_file_column_problem(tmp_path):
    bad = tmp_path / "bad.csv"
    pd.DataFrame({"time_s": [0.0, 1.0, 2.0, 3.0], "speed_kmh": [0.0, 5.0, -3.0, 0.0]}).to_csv(bad, index=False)
    res = runner.invoke(app, ["simulate", "--cycle", str(bad)])
    assert res.exit_code == 2
    assert "bad.csv" in res.output and "speed_kmh" in res.output and "-3" in res.output
    missing = tmp_path / "nospeed.csv"
    pd.DataFrame({"time_s": [0.0, 1.0]}).to_csv(missing, index=False)
    res = runner.invoke(app, ["simulate", "--cycle", str(missing)])
    assert res.exit_code == 2 and "nospeed.csv" in res.output and "speed" in res.output


def test_sweep_and_summary_end_to_end(short_cycle_csv, tmp_path):
    out = tmp_path / "sw"
    res = runner.invoke(app, ["sweep", "--cycle", str(short_cycle_csv), "-n", "32", "--sampler", "lhs",
                              "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["n"] == 32
    assert set(summary["outputs"]) == {"energy_per_km_kwh", "cell_energy_per_km_kwh", "pack_energy_used_kwh",
                                       "peak_power_kw", "min_soc", "final_soc"}
    res = runner.invoke(app, ["summary", str(out)])
    assert res.exit_code == 0 and "energy_per_km_kwh" in res.output
    res = runner.invoke(app, ["sweep", "--cycle", str(short_cycle_csv), "--spec", "no-such-spec", "-n", "4"])
    assert res.exit_code == 2 and "no-such-spec" in res.output


def test_every_failure_is_one_line_on_stderr_with_exit_code_2(short_cycle_csv, tmp_path):
    for args in (["cycles", "synth", "--set", "accel_mps2", "--out", str(tmp_path / "x.csv")],
                 ["cycles", "stats", str(tmp_path / "missing.csv")],
                 ["sweep", "--cycle", str(short_cycle_csv), "--sampler", "grid"],
                 ["summary", str(tmp_path)],
                 ["sensitivity", "--method", "corr", "--out", str(tmp_path / "s")]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert res.stdout == "" and res.stderr.startswith("error: ") and res.stderr.count("\n") == 1, args


def test_one_set_parser_types_values():
    from ebus_mc.cli._common import parse_sets

    got = parse_sets(["vehicle.mass_kg=14000", "a = 0.5", "b=none", "c=true", "d=[1, 2]", "e=periodic", "f=x=y"])
    assert got == {"vehicle.mass_kg": 14000, "a": 0.5, "b": None, "c": True, "d": (1, 2), "e": "periodic",
                   "f": "x=y"}


def test_commands_that_simulate_nothing_do_not_import_jax_pandas_or_matplotlib():
    import subprocess
    import sys

    code = ("import sys; from typer.testing import CliRunner; from ebus_mc.cli import app; "
            "r = CliRunner().invoke(app, ['--help']); assert r.exit_code == 0, r.output; "
            "r = CliRunner().invoke(app, ['sweep', '--help']); assert r.exit_code == 0, r.output; "
            "print(sorted(m for m in ('jax', 'pandas', 'matplotlib', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_console_script_fast_exit_keeps_exit_code_and_output(tmp_path):
    """``ebus_mc.cli.main`` (the console script) ends with os._exit after the command: the exit code and
    everything printed must survive it (stdout piped, so it is block-buffered until the flush)."""
    import subprocess
    import sys

    def run(*args, **env):
        return subprocess.run([sys.executable, "-c", "from ebus_mc.cli import main; main()", *args],
                              capture_output=True, text=True, timeout=120, env={**os.environ, **env})

    bad = run("simulate", "--cycle", str(tmp_path / "no-such-cycle.csv"))
    assert bad.returncode == 2 and bad.stderr.startswith("error:") and "no-such-cycle" in bad.stderr
    ok = run("--help")
    assert ok.returncode == 0 and "Usage" in ok.stdout and "sweep" in ok.stdout
    slow = run("simulate", "--cycle", str(tmp_path / "no-such-cycle.csv"), EBUS_MC_FAST_EXIT="0")
    assert slow.returncode == 2 and slow.stderr == bad.stderr


def test_mission_flags_default_to_mission_options():
    """The measured-mission flags (declared once in cli._common) default to MissionOptions' own values: a
    mission read by the CLI without flags is read as the library reads it."""
    import dataclasses

    from ebus_mc.cli._common import MISSION_OPTIONS
    from ebus_mc.cycles.missions import MissionOptions

    defaults = {f.name: f.default for f in dataclasses.fields(MissionOptions)}
    assert set(MISSION_OPTIONS) == set(defaults)
    assert {k: opt.default for k, opt in MISSION_OPTIONS.items()} == defaults
