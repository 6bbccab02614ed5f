"""Pull-out and pull-in: with ``--depot`` every block leaves the depot empty for its first stop and comes back
after its last trip; both legs are driven, start the day at the depot SOC and count in the block's energy,
lowest SOC, required energy and feasibility."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ebus_mc.cli import app
from ebus_mc.model import SimConfig
from ebus_mc.networks import NetworkError, import_feed, write_network
from ebus_mc.networks.blocks import BlockRule, depot_legs, parse_depot
from ebus_mc.networks.sweep import NetworkSettings, run_network
from ebus_mc.noise.spec import load_spec
from ebus_mc.params import load_params
from network_feeds import LAT0, lon_at, write_feed

CFG = SimConfig(dt=0.1)
EXACT = {"running_time_cv": 0.0, "signal_stops_per_km": 0.0}
# the default tiny feed: T1 from P0 (x = 0) to P2 (1.5 km), T2 back to P0, one block; the depot 1 km west of P0
DEPOT = (LAT0, lon_at(-1000.0))


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    return import_feed(write_feed(tmp_path_factory.mktemp("dp") / "f"), date="20240102")


@pytest.fixture(scope="module")
def runs(net, tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")

    def run(depot, name):
        return run_network(net, load_spec("ztbus-zurich"), n=8, out_dir=base / name, config=CFG, schedule=EXACT,
                           settings=NetworkSettings(variants=2, depot=depot), progress=False, params=load_params())

    return run(DEPOT, "depot"), run(None, "none")


def test_the_depot_legs_are_the_block_rules_estimate(net):
    (ids,) = net.block_trips().values()
    rule = BlockRule()
    (out_m, out_s), (in_m, in_s) = depot_legs(net.trips, net.stops, ids, DEPOT, rule)
    assert ids == ["T1", "T2"]
    assert out_m == pytest.approx(1.3 * 1000.0, rel=2e-3) and in_m == pytest.approx(out_m, rel=1e-9)
    assert out_s == pytest.approx(out_m / (20.0 / 3.6), rel=1e-12)
    # a depot at the first stop: no pull-out driven
    assert depot_legs(net.trips, net.stops, ids, parse_depot("P0", net.stops), rule)[0] == (0.0, 0.0)


@pytest.mark.parametrize("text, match", [("47.1", "expected LAT,LON in degrees or a stop_id"),
                                         ("abc,8", "expected LAT,LON in degrees or a stop_id"),
                                         ("95,8", "expected a latitude in -90..90")])
def test_a_bad_depot_is_named(net, text, match):
    with pytest.raises(NetworkError, match=match) as e:
        parse_depot(text, net.stops)
    assert repr(text) in str(e.value)


def test_a_block_pulls_out_from_the_depot_and_in_to_it(runs, net):
    with_depot, without = runs
    trips = pd.read_parquet(with_depot / "trips.parquet")
    legs = pd.read_parquet(with_depot / "deadheads.parquet")
    t1, t2 = (trips[trips["trip_id"] == t].sort_values("sample").reset_index(drop=True) for t in ("T1", "T2"))
    out = legs[legs["leg"] == "pull_out"].sort_values("sample").reset_index(drop=True)
    back = legs[legs["leg"] == "pull_in"].sort_values("sample").reset_index(drop=True)
    assert len(out) == len(back) == 8 and set(legs["leg"]) == {"pull_out", "pull_in"}
    assert set(out["status"]) == set(back["status"]) == {"ok"}
    assert (out["from_stop_id"] == "depot").all() and (out["to_stop_id"] == "P0").all() and (out["position"] == 0).all()
    assert (back["from_stop_id"] == "P0").all() and (back["to_stop_id"] == "depot").all()
    assert (back["position"] == 2).all() and (back["from_trip_id"] == "T2").all()
    assert np.allclose(out["distance_km"], 1.3, rtol=2e-3) and np.allclose(back["distance_km"], 1.3, rtol=2e-3)
    # the day starts at the depot SOC; the first trip where the pull-out left it; the pull-in where the last left it
    assert np.all(out["soc_start"] == 0.9) and np.all(out["soc_end"] < 0.9)
    assert np.array_equal(t1["soc_start"].to_numpy(), out["soc_end"].to_numpy())
    assert np.array_equal(back["soc_start"].to_numpy(), t2["soc_end"].to_numpy())
    # the trips run as without a depot, only from a lower SOC: the same distance, nearly the same energy
    plain = pd.read_parquet(without / "trips.parquet").sort_values(["position", "sample"]).reset_index(drop=True)
    mine = trips.sort_values(["position", "sample"]).reset_index(drop=True)
    assert np.array_equal(mine["distance_km"].to_numpy(), plain["distance_km"].to_numpy())
    assert np.allclose(mine["energy_kwh"], plain["energy_kwh"], rtol=5e-3)
    assert (plain.loc[plain["position"] == 0, "soc_start"] == 0.9).all()
    # the block: its lowest SOC is the pull-in's, its required energy counts from the depot, its kWh/km has both
    blocks = pd.read_parquet(with_depot / "blocks.parquet").sort_values("sample").reset_index(drop=True)
    assert np.allclose(blocks["min_soc"], np.minimum(back["soc_min"], t2["soc_min"]))
    cap = t1["capacity_kwh"].to_numpy()
    assert np.allclose(blocks["required_usable_kwh"], (0.9 - blocks["min_soc"]) * cap)
    e = t1["energy_kwh"] + t2["energy_kwh"] + out["energy_kwh"] + back["energy_kwh"] - t1["layover_charged_kwh"]
    per_km = e / (t1["distance_km"] + t2["distance_km"] + out["distance_km"] + back["distance_km"])
    s = json.loads((with_depot / "network_summary.json").read_text())
    blk = s["blocks"][0]
    assert blk["energy_per_km_kwh"]["p50"] == pytest.approx(float(np.median(per_km)), rel=1e-9)
    assert blk["pull_out_km"] == pytest.approx(1.3, rel=2e-3) and blk["deadheads"] == 0
    assert s["routes"][0]["samples"] + s["routes"][1]["samples"] == 16   # the routes: trips alone
    plain_blocks = pd.read_parquet(without / "blocks.parquet").sort_values("sample").reset_index(drop=True)
    assert np.all(blocks["required_usable_kwh"] > plain_blocks["required_usable_kwh"])


def test_a_pull_in_that_cannot_be_made_fails_the_block(net, tmp_path, monkeypatch):
    from ebus_mc.cycles.synth.factors import MissionFactorError
    from ebus_mc.networks import missions

    real = missions.depot_mission

    def refuse_in(net_, trip_id, pull, *a, **kw):
        if pull == "in":
            raise MissionFactorError("mission factor 'x' = 1: refused for the test")
        return real(net_, trip_id, pull, *a, **kw)

    monkeypatch.setattr(missions, "depot_mission", refuse_in)
    out = run_network(net, load_spec("ztbus-zurich"), n=8, out_dir=tmp_path / "r", config=CFG, schedule=EXACT,
                      settings=NetworkSettings(variants=2, depot=DEPOT), progress=False, params=load_params())
    legs = pd.read_parquet(out / "deadheads.parquet")
    assert (legs.loc[legs["leg"] == "pull_in", "status"] == "no_mission").all()
    blocks = pd.read_parquet(out / "blocks.parquet")
    assert not blocks["feasible"].any() and set(blocks["status"]) == {"trip2:pull_in_no_mission"}
    # the summary's empty km are the planned legs', also where a leg did not run (its status says so)
    blk = json.loads((out / "network_summary.json").read_text())["blocks"][0]
    assert blk["pull_in_km"] == pytest.approx(1.3, rel=2e-3) and blk["pull_out_km"] == pytest.approx(1.3, rel=2e-3)


def test_the_cli_names_a_bad_depot(net, tmp_path):
    folder = write_network(net, tmp_path / "NET")
    res = CliRunner().invoke(app, ["network", "sweep", str(folder), "--out", str(tmp_path / "o"), "-n", "8",
                                   "--depot", "200,8"])
    assert res.exit_code == 2, res.output
    assert "--depot '200,8'" in res.output and "latitude in -90..90" in res.output


def test_the_report_names_the_bus_and_counts_the_empty_km(net, tmp_path):
    """The network report's block charts name the bus of the run (its manifest), not the default bus, and its
    block table gives the empty kilometres (deadheads and depot legs)."""
    from ebus_mc.report.network import build_network_report
    from ebus_mc.report.subject import subject_of

    folder = write_network(net, tmp_path / "NET")
    from ebus_mc.networks import load_network

    out = run_network(load_network(folder), load_spec("ztbus-zurich"), n=8, out_dir=tmp_path / "r", config=CFG,
                      schedule=EXACT, settings=NetworkSettings(variants=2, depot=DEPOT), progress=False,
                      params=load_params(vehicle="ztbus-19m"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert subject_of(manifest).bus.startswith("ztbus-19m")
    page = (build_network_report(out, tmp_path / "rep") / "index.html").read_text()
    assert "empty km (deadheads, depot)" in page and "<td>2.6" in page
