"""Network sweeps: bucket padding leaves a trip's energy alone; SOC carried through layovers and chargers."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from ebus_mc.model import SimConfig
from ebus_mc.networks import import_feed
from ebus_mc.networks.missions import ScheduleFactors, schedule_mission
from ebus_mc.networks.sweep import NetworkSettings, bucket_of, evaluate_trip, run_network
from ebus_mc.noise.spec import load_spec
from ebus_mc.params import load_params
from network_feeds import write_feed

CFG = SimConfig(dt=0.1)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    trips = [("T1", 0, [("08:00:00", "08:00:00"), ("08:02:00", "08:02:30"), ("08:05:00", "08:05:00")]),
             ("T2", 1, [("08:15:00", "08:15:00"), ("08:17:30", "08:17:30"), ("08:20:00", "08:20:00")])]
    return import_feed(write_feed(tmp_path_factory.mktemp("feed") / "f", trips=trips), date="20240102")


@pytest.mark.slow
def test_padding_to_a_bucket_does_not_change_a_trips_outputs(tiny):
    spec = load_spec("paper-2018")
    c = schedule_mission(tiny, "T1", seed=1, schedule=ScheduleFactors(signal_stops_per_km=0.0))
    assert bucket_of(c.duration_s) == 300.0
    from ebus_mc.runs.sweep import draw_table

    rows = draw_table(spec, 8, "sobol", 0)
    variant = np.zeros(8, dtype=int)
    a = evaluate_trip(spec, rows, [c], variant, load_params(), CFG, {})
    b = evaluate_trip(spec, rows, [c], variant, load_params(), CFG, {}, bucket_s=1800.0)   # padded 3x as long
    for k in ("net_battery_energy_kwh", "energy_per_km_kwh", "distance_km", "peak_power_kw", "final_soc",
              "aux_energy_kwh", "duration_s"):
        assert np.allclose(a[k], b[k], rtol=1e-6, atol=1e-9), k
    assert (a["status"] == "ok").all()


def test_block_soc_carried_through_layovers_and_charger_and_resumed(tiny, tmp_path):
    spec = load_spec("paper-2018")
    st = NetworkSettings(variants=2, layover_aux_kw=5.0)
    out = run_network(tiny, spec, n=8, out_dir=tmp_path / "run", config=CFG, settings=st, progress=False,
                      params=load_params())
    trips = pd.read_parquet(out / "trips.parquet")
    assert len(trips) == 2 * 8 and set(trips["status"]) == {"ok"}
    t1, t2 = (trips[trips["position"] == k].sort_values("sample") for k in (0, 1))
    # the layover (10 min) draws 5 kW from the battery: SOC falls, the next trip starts where it left
    assert np.allclose(t1["layover_s"], 600.0)
    assert np.all(t1["layover_soc_end"].to_numpy() < t1["soc_end"].to_numpy())
    assert np.allclose(t2["soc_start"].to_numpy(), t1["layover_soc_end"].to_numpy())
    drawn = -t1["layover_charged_kwh"].to_numpy()
    assert np.allclose(drawn, 5.0 * 600 / 3600, rtol=0.05)   # ~ aux energy at the terminals (battery loss small)
    blocks = pd.read_parquet(out / "blocks.parquet")
    assert len(blocks) == 8 and blocks["feasible"].all()
    assert np.allclose(np.stack(blocks["soc_trip_end"].to_numpy())[:, 1], t2["soc_end"].to_numpy())
    s = json.loads((out / "network_summary.json").read_text())
    r = s["routes"][0]["energy_per_km_kwh"]
    assert r["p5"] <= r["p50"] <= r["p95"] and s["blocks"][0]["p_finish"] == 1.0
    # no charger given: sizing replays one at every layover; this block needs none at 95 %
    assert s["blocks"][0]["sizing"]["min_charger_kw"]["0.95"] == 0.0
    # a charger at the terminus where T1 ends: the layover charges instead
    last = tiny.trip("T1")["last_stop_id"]
    out2 = run_network(tiny, spec, n=8, out_dir=tmp_path / "charged", config=CFG, progress=False,
                       settings=NetworkSettings(variants=2, chargers=((last, 150.0),)), params=load_params())
    c1 = pd.read_parquet(out2 / "trips.parquet").query("position == 0").sort_values("sample")
    assert np.all(c1["layover_soc_end"].to_numpy() > c1["soc_end"].to_numpy())
    assert np.all(c1["layover_charged_kwh"] > 0)
    # rerun: the block's chunk is reused, the tables are the same
    again = run_network(tiny, spec, n=8, out_dir=tmp_path / "run", config=CFG, settings=st, progress=False,
                        params=load_params())
    assert json.loads((again / "timings.json").read_text())["blocks_resumed"] == 1
    pd.testing.assert_frame_equal(pd.read_parquet(again / "trips.parquet"), trips)


def test_a_trip_without_a_mission_is_counted_not_dropped(tiny, tmp_path, monkeypatch):
    from ebus_mc.cycles.synth.factors import MissionFactorError
    from ebus_mc.networks import missions

    real = missions.schedule_mission

    def refuse_t2(net, trip_id, *a, **kw):
        if trip_id == "T2":
            raise MissionFactorError("mission factor 'x' = 1: refused for the test")
        return real(net, trip_id, *a, **kw)

    monkeypatch.setattr(missions, "schedule_mission", refuse_t2)
    out = run_network(tiny, load_spec("paper-2018"), n=8, out_dir=tmp_path / "run", config=CFG,
                      settings=NetworkSettings(variants=1), progress=False, params=load_params())
    trips = pd.read_parquet(out / "trips.parquet")
    assert len(trips) == 16 and (trips.loc[trips["trip_id"] == "T2", "status"] == "no_mission").all()
    blocks = pd.read_parquet(out / "blocks.parquet")
    assert not blocks["feasible"].any() and set(blocks["status"]) == {"trip2:no_mission"}
    s = json.loads((out / "network_summary.json").read_text())
    assert s["blocks"][0]["p_finish"] == 0.0 and s["blocks"][0]["infeasible_why"] == {"trip2:no_mission": 8}
    assert s["network"]["status_counts"] == {"ok": 8, "no_mission": 8}


def test_root_api_network(tiny, tmp_path):
    import ebus_mc

    r = ebus_mc.network(tiny, spec="paper-2018", n=8, out=tmp_path / "api", variants=1, dt=0.1)
    assert isinstance(r, ebus_mc.NetworkResult) and len(r.trips) == 16 and len(r.blocks) == 8
    assert r.summary["network"]["trips"] == 2 and (r.folder / "network_summary.json").is_file()
