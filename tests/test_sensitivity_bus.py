"""Sensitivity on the bus model itself (skipped until the model, engine and default spec import).

A short stop-and-go cycle (2 x 60 s, 0 -> 40 km/h -> 0, flat) keeps these
fast; the default integrator and time step are used, as in production.
"""

from __future__ import annotations

import numpy as np
import pytest

from ebus_mc.cycles.core import Cycle
from ebus_mc.params import load_params

model = pytest.importorskip("ebus_mc.model")


@pytest.fixture(scope="module")
def short_cycle() -> Cycle:
    t = np.arange(0.0, 121.0, 1.0)
    v = np.interp(t, [0, 12, 40, 51, 60, 72, 100, 111, 120], [0, 11.1, 11.1, 0, 0, 11.1, 11.1, 0, 0])
    return Cycle("sensitivity-test", t, v, np.array([0.0, 2000.0]), np.array([0.0, 0.0]),
                 source="tests/test_sensitivity_bus.py", synthesized=True)


@pytest.fixture(scope="module")
def grad_result(short_cycle):
    from ebus_mc.sensitivity import bus_elasticities
    return bus_elasticities(short_cycle, params=load_params())


@pytest.mark.slow
def test_bus_elasticities_match_central_differences(short_cycle, grad_result):
    """Autodiff through the whole simulation vs central differences of it: within 2 % for the top parameters."""
    from ebus_mc.sensitivity import bus_model_fn, check_against_finite_differences

    if grad_result.meta["n_nonfinite"]:
        pytest.fail("the model is not differentiable at nominal: " + grad_result.meta["notes"][-1])
    top = grad_result.tables["energy_per_km_kwh"]
    # physics sanity: more mass or rolling resistance costs energy, better gears save it
    e = top.set_index("factor")["value"]
    assert e["vehicle.mass_kg"] > 0 and e["vehicle.rolling_resistance"] > 0 and e["vehicle.gear_efficiency"] < 0
    fn, args = bus_model_fn(short_cycle)
    check = check_against_finite_differences(grad_result, fn, load_params(), output="energy_per_km_kwh", top=8,
                                             h=0.01, args=args)
    finer = check_against_finite_differences(grad_result, fn, load_params(), output="energy_per_km_kwh", top=8,
                                             h=0.003, args=args)
    # A difference quotient is a reference only where it has converged in h. One that moves with h is a
    # response that is not smooth at the 1 % scale: here the field-weakening margin, whose effect passes
    # through the voltage-limit regime switch (FD -0.28 / -0.26 / -0.15 / -0.08 at h = 0.1 / 0.3 / 1 / 3 %).
    converged = (check["finite_difference"] - finer["finite_difference"]).abs() < 0.01 * check["finite_difference"].abs()
    # measured: 7 of the 8 converge (all but the field-weakening margin); >= 6 leaves room for one more
    # parameter near a regime switch, and the 2 % check below still covers at least 6
    assert converged.sum() >= 6, check.assign(fd_h0003=finer["finite_difference"]).to_string()
    assert (check.loc[converged, "rel_error"] < 0.02).all(), check.to_string()


@pytest.mark.slow
def test_bus_rankings_agree_across_methods(short_cycle, grad_result):
    """Sobol' ST, Morris mu*, OAT range and the spread-weighted elasticity name the same top factors.

    Raw |elasticity| is not expected to agree: it is per percent of a
    parameter whatever that parameter's spread (gear efficiency and
    temperature in kelvin rank high by it), see docs/sensitivity.md.
    """
    noise = pytest.importorskip("ebus_mc.noise.spec")
    pytest.importorskip("ebus_mc.runs.engine")
    from ebus_mc.sensitivity import compare_rankings, run_methods

    spec = noise.load_spec("paper-2018")
    results = run_methods(["sobol", "morris", "oat"], problem=spec, cycle=short_cycle, params=load_params(),
                          n=128, trajectories=16,
                          accept=("voltage_limit", "tracking", "incomplete"), max_failed_fraction=0.25)
    results["grad"] = grad_result
    table, summary = compare_rankings(results, "energy_per_km_kwh", problem=spec, top=3)
    tops = summary["top"]
    assert tops["sobol"][0] == tops["oat"][0] == tops["morris"][0], summary
    assert len(set(tops["sobol"]) & set(tops["oat"])) >= 2, summary
    assert len(set(tops["sobol"]) & set(tops["morris"])) >= 2, summary
    if grad_result.meta["n_nonfinite"] == 0:  # (needs a differentiable model: see the FD test)
        t = table.set_index("factor")
        # the gradient ranks only factors with a nonzero nominal value and a continuous range (not headwind,
        # nominal 0; not the string count): compare with the OAT order among those
        rankable = t[np.isfinite(t["grad_linear_swing"])].sort_values("oat_rank").index[:3]
        assert set(tops["grad_linear_swing"]) == set(rankable), summary
        # where the model is smooth over a factor's p5-p95 band, elasticity x spread = OAT swing; ambient
        # temperature is smooth too on the paper's bus (fuel-fired heating: it acts through air density)
        for name in ("rolling_resistance", "payload", "aux_power", "ambient_temperature"):
            assert t.at[name, "grad_linear_swing"] == pytest.approx(t.at[name, "oat_value"], rel=0.10), name
    # the OAT tornado and the Sobol' intervals are in the results as promised
    assert {"ST_conf", "S1_conf"} <= set(results["sobol"].tables["energy_per_km_kwh"].columns)
    assert results["sobol"].meta["n_runs"] == 128 * (len(spec.factor_names) + 2)


@pytest.mark.slow
def test_cli_oat_on_a_cycle_file(tmp_path, short_cycle):
    """The CLI's model path: spec + cycle file -> one batched OAT evaluation -> files and JSON."""
    import json

    import pandas as pd
    from typer.testing import CliRunner

    from ebus_mc.cli import app

    pytest.importorskip("ebus_mc.runs.engine")
    pytest.importorskip("ebus_mc.cycles.io")
    path = tmp_path / "short.csv"
    pd.DataFrame({"time_s": short_cycle.time_s, "speed_mps": short_cycle.speed_mps}).to_csv(path, index=False)
    out = tmp_path / "sens"
    result = CliRunner().invoke(app, ["sensitivity", "--method", "oat", "--cycle", str(path), "--out", str(out),
                                      "--json", "--accept", "voltage_limit"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    rows = data["oat"]["energy_per_km_kwh"]
    assert rows[0]["rank"] == 1 and rows[0]["value"] >= rows[-1]["value"]
    assert {"range", "swing", "low", "high", "nominal", "x_low", "x_high"} <= set(rows[0])
    assert (out / "oat" / "energy_per_km_kwh.png").stat().st_size > 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["oat"]["n_runs"] == 2 * len(rows) + 1 and meta["run"]["accept"] == ["voltage_limit"]
