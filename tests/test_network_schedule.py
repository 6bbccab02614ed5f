"""A spec's [schedule] table: the schedule missions' factors, validated on load, inherited, overridden by flags."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pandas as pd
import pytest

from ebus_mc.cycles.synth.schedule import SCHEDULE_RANGES, ScheduleFactors
from ebus_mc.model import SimConfig
from ebus_mc.networks import import_feed
from ebus_mc.networks.missions import schedule_mission
from ebus_mc.networks.sweep import NetworkSettings, network_spec, run_network, spec_schedule
from ebus_mc.noise.spec import SpecError, load_spec
from ebus_mc.params import load_params
from network_feeds import write_feed

CFG = SimConfig(dt=0.1)


def child_spec(tmp_path, body: str, name: str = "child.toml", parent: str = "paper-2018"):
    path = tmp_path / name
    path.write_text(f'[meta]\nname = "{path.stem}"\nextends = "{parent}"\n\n' + textwrap.dedent(body))
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    trips = [("T1", 0, [("08:00:00", "08:00:00"), ("08:02:00", "08:02:30"), ("08:05:00", "08:05:00")]),
             ("T2", 1, [("08:15:00", "08:15:00"), ("08:17:30", "08:17:30"), ("08:20:00", "08:20:00")])]
    return import_feed(write_feed(tmp_path_factory.mktemp("feed") / "f", trips=trips), date="20240102")


def test_no_schedule_table_is_the_defaults_and_the_table_is_read_and_inherited(tmp_path):
    for name in ("paper-2018", "paper-2018-missions"):
        assert spec_schedule(load_spec(name)) == ScheduleFactors()
    # ztbus-zurich's road limit stays the schedule's max_speed_kmh, as before the [schedule] table existed
    assert spec_schedule(load_spec("ztbus-zurich")) == ScheduleFactors(max_speed_kmh=50.0)
    parent = child_spec(tmp_path, "[schedule]\nrunning_time_cv = 0.2\nsignal_wait_s = 35\n", "parent.toml")
    spec = load_spec(parent)
    assert dict(spec.schedule_base) == {"running_time_cv": 0.2, "signal_wait_s": 35.0}
    assert spec.to_dict()["schedule"] == {"running_time_cv": 0.2, "signal_wait_s": 35.0}
    assert "schedule" not in load_spec("paper-2018").to_dict()       # an old spec's manifest is unchanged
    child = load_spec(child_spec(tmp_path, "[schedule]\nsignal_wait_s = 10.0\nsignal_stops_per_km = 1.5\n",
                                 parent=str(parent)))
    sch = spec_schedule(child)
    assert (sch.running_time_cv, sch.signal_wait_s, sch.signal_stops_per_km) == (0.2, 10.0, 1.5)
    # later entries win: defaults < [mission] road limit < [schedule] < the overrides (flags given)
    road = load_spec(child_spec(tmp_path, "[schedule]\nmax_speed_kmh = 60.0\n", "road.toml", parent="ztbus-zurich"))
    assert spec_schedule(road).max_speed_kmh == 60.0
    assert spec_schedule(child, {"signal_wait_s": 4.0}).signal_wait_s == 4.0
    assert spec_schedule(child, {"signal_wait_s": 4.0}).running_time_cv == 0.2


@pytest.mark.parametrize("body, pattern", [
    ("[schedule]\nrunning_time_cv = 1.5\n", r"\[schedule\]: schedule factor 'running_time_cv' = 1.5: expected 0 to 1"),
    ("[schedule]\nsignal_stops_per_km = -1\n", r"'signal_stops_per_km' = -1.0: expected 0 to 10"),
    ("[schedule]\nsignal_wait_s = 'long'\n", r"'signal_wait_s' = 'long': must be a number"),
    ("[schedule]\nsignal_wait_s = true\n", r"'signal_wait_s' = True: must be a number"),
    ("[schedule]\nsignal_waits = 20\n", r"unknown schedule factor 'signal_waits' = 20.*did you mean 'signal_wait_s'"),
    ("[schedule]\nmax_speed_kmh = 5\n", r"'max_speed_kmh' = 5.0: expected 10 to 120 km/h"),
])
def test_a_bad_schedule_table_is_one_error_naming_file_key_and_value(tmp_path, body, pattern):
    path = child_spec(tmp_path, body, "bad.toml")
    with pytest.raises(SpecError, match=pattern) as info:
        load_spec(path)
    assert str(path.resolve()) in str(info.value) and len(str(info.value).splitlines()) == 1


def test_a_schedule_that_is_not_a_table_is_refused(tmp_path):
    path = tmp_path / "flat.toml"
    path.write_text('schedule = 3\n[meta]\nextends = "paper-2018"\n')
    with pytest.raises(SpecError, match=r"flat.toml: \[schedule\] must be a table"):
        load_spec(path)


def test_ranges_are_declared_once():
    # the spec's table and ScheduleFactors.validate check the same fields
    assert set(SCHEDULE_RANGES) == set(ScheduleFactors().to_dict())


def test_the_table_sets_the_missions_and_old_specs_give_the_same_results(tiny, tmp_path):
    st = NetworkSettings(variants=1)
    p = load_params()
    base = run_network(tiny, load_spec("paper-2018"), n=8, out_dir=tmp_path / "base", config=CFG, settings=st,
                       progress=False, params=p)
    # a table that states the defaults changes nothing, value for value
    same = child_spec(tmp_path, "[schedule]\n" + "".join(f"{k} = {v!r}\n" for k, v in ScheduleFactors().to_dict().items()),
                      "same.toml")
    again = run_network(tiny, load_spec(same), n=8, out_dir=tmp_path / "same", config=CFG, settings=st,
                        progress=False, params=p)
    for name in ("trips.parquet", "blocks.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(base / name), pd.read_parquet(again / name), check_exact=True)
    # a table with more signal stops and a longer wait: the missions have them, and the flag-like override wins
    busy = load_spec(child_spec(tmp_path, "[schedule]\nsignal_stops_per_km = 3.0\nsignal_wait_s = 40.0\n",
                                "busy.toml"))
    _, style, _ = network_spec(busy)
    c_default = schedule_mission(tiny, "T1", style, seed=3, schedule=spec_schedule(load_spec("paper-2018")))
    c_busy = schedule_mission(tiny, "T1", style, seed=3, schedule=spec_schedule(busy))
    assert len(c_busy.meta["signal_positions_m"]) > len(c_default.meta["signal_positions_m"])
    assert c_busy.meta["schedule"]["signal_wait_s"] == 40.0
    run = run_network(tiny, busy, n=8, out_dir=tmp_path / "busy", config=CFG, settings=st, progress=False,
                      params=p, schedule={"signal_wait_s": 5.0})
    s = json.loads((run / "network_summary.json").read_text())["settings"]["schedule"]
    assert (s["signal_stops_per_km"], s["signal_wait_s"]) == (3.0, 5.0)
    e0 = pd.read_parquet(base / "trips.parquet")["energy_kwh"].to_numpy()
    e1 = pd.read_parquet(run / "trips.parquet")["energy_kwh"].to_numpy()
    assert not np.array_equal(e0, e1)


def test_cli_flags_override_the_spec_only_when_given(tiny, tmp_path):
    from typer.testing import CliRunner

    from ebus_mc.cli import app
    from ebus_mc.networks import write_network

    net = tmp_path / "net"
    write_network(tiny, net)
    spec = child_spec(tmp_path, "[schedule]\nrunning_time_cv = 0.2\nsignal_wait_s = 30.0\n", "cli.toml")
    common = ["network", "sweep", str(net), "--spec", str(spec), "-n", "8", "--variants", "1", "--dt", "0.1",
              "--no-progress"]
    r = CliRunner().invoke(app, common + ["--out", str(tmp_path / "a")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, common + ["--out", str(tmp_path / "b"), "--signal-wait-s", "12"])
    assert r.exit_code == 0, r.output
    a, b = (json.loads((tmp_path / d / "network_summary.json").read_text())["settings"]["schedule"] for d in "ab")
    assert (a["running_time_cv"], a["signal_wait_s"]) == (0.2, 30.0)
    assert (b["running_time_cv"], b["signal_wait_s"]) == (0.2, 12.0)
    r = CliRunner().invoke(app, common + ["--out", str(tmp_path / "c"), "--running-time-cv", "3"])
    assert r.exit_code == 2 and "--running-time-cv 3: schedule factor 'running_time_cv' = 3.0: expected 0 to 1" \
        in " ".join(r.output.split())
    assert not (tmp_path / "c").exists()
