"""validate.py: simulated against measured, on a mission whose 'measured' power the model itself made."""

import json
from pathlib import Path

import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.cycles.core import Cycle, flat_grade
from ebus_mc.params import load_vehicle, replace_path
from ebus_mc.measured.validate import compare, validate

ZTBUS = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ztbus"
MISSION = ZTBUS / "B183_2021-07-26_03-53-27_2021-07-26_07-18-47.csv"


def model_made_mission(params, n_stops=3):
    t = np.arange(0.0, 60.0 * n_stops + 0.5, 1.0)
    one = lambda tt: np.interp(tt % 60.0, [0.0, 10.0, 35.0, 50.0, 60.0], [0.0, 9.0, 9.0, 0.0, 0.0])
    v = one(t)
    gx, g = flat_grade()
    ch = {"passengers": np.full(t.size, 10.0), "ambient_temperature_c": np.full(t.size, 5.0),
          "grid_available": (t > 90).astype(float)}
    base = Cycle("made", t, v, gx, g, channels=ch)
    _, tr = model.run(base, params, model.SimConfig(trace=True))
    # the model's 1 s mean power, as a 1 Hz logger's samples whose trapezoid means reproduce it
    p_mean = 1000.0 * tr.battery_power_kw.to_numpy()
    p = np.zeros(t.size)
    for i, m in enumerate(p_mean):
        p[i + 1] = 2.0 * m - p[i]
    ch["measured_power_w"] = p
    return base


def test_validating_the_model_against_itself_gives_zero_error(tmp_path):
    p = load_vehicle("ztbus-19m")
    mission = model_made_mission(p)
    r = validate(mission, p, out_dir=tmp_path)
    assert abs(r["rel_error"]) < 2e-3 and r["power_rmse_kw"] < 0.05 and r["power_corr"] > 0.9999
    assert r["measured_positive_kwh"] == pytest.approx(r["simulated_positive_kwh"], rel=1e-3)
    for name in ("validation.json", "power.png", "cumulative_energy.png", "scatter.png", "trace.parquet"):
        assert (tmp_path / name).is_file()
    assert json.loads((tmp_path / "validation.json").read_text())["rel_error"] == r["rel_error"]
    # a heavier bus on the same mission: more energy, the error says so with the right sign
    heavy = validate(mission, replace_path(p, "vehicle.mass_kg", 24000.0))
    assert heavy["rel_error"] > 0.02
    # a window: the figures of the second half only
    _, tr = model.run(mission, p, model.SimConfig(trace=True))
    half = compare(mission, tr, start_s=90.0)
    assert half["start_s"] == 90.0 and half["samples"] == 90 and abs(half["rel_error"]) < 2e-3


@pytest.mark.skipif(not MISSION.is_file(), reason="../shared/data/ztbus not available")
def test_cli_validate_json_keys(tmp_path):
    from typer.testing import CliRunner

    from ebus_mc.cli import app

    r = CliRunner().invoke(app, ["validate", "--vehicle", "ztbus-19m", "--mission", str(MISSION), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    for key in ("measured_kwh_per_km", "simulated_kwh_per_km", "rel_error", "power_rmse_kw", "power_corr"):
        assert np.isfinite(out[key])
    assert out["measured_kwh_per_km"] == pytest.approx(1.229, abs=1e-3)   # the data README's figure
