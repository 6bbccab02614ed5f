"""calibrate.py: recovers known parameters from a mission the model itself made (perturb, simulate, fit,
compare within the reported uncertainty); writes a usable vehicle file and noise spec."""

import json

import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.measured.calibrate import CalibrationError, calibrate, check_free, write_calibration
from ebus_mc.cycles.core import Cycle
from ebus_mc.noise.spec import load_spec
from ebus_mc.params import get_path, load_vehicle, parameter_table, replace_path

FREE = ("vehicle.rolling_resistance", "auxiliary.constant_power_w")


def made_mission(params, noise_kw, seed=0):
    """Four stop-to-stop runs over a hill, standstills with doors open; 'measured' = the model + noise."""
    t = np.arange(0.0, 320.0 + 0.5, 1.0)
    v = np.interp(t % 80.0, [0.0, 12.0, 50.0, 65.0, 80.0], [0.0, 10.0, 10.0, 0.0, 0.0])
    x = np.linspace(0.0, 3000.0, 61)
    grade = 0.03 * np.sin(2 * np.pi * x / 1500.0)
    ch = {"passengers": np.where(t < 160, 10.0, 25.0), "ambient_temperature_c": np.full(t.size, 20.0),
          "grid_available": np.ones(t.size)}
    mission = Cycle("made", t, v, x, grade, channels=ch)
    _, tr = model.run(mission, params, model.SimConfig(trace=True))
    rng = np.random.default_rng(seed)
    p_mean = 1000.0 * (tr.battery_power_kw.to_numpy() + rng.normal(0.0, noise_kw, len(tr)))
    p = np.zeros(t.size)
    p[0] = p_mean[0]
    for i, m in enumerate(p_mean):          # 1 Hz samples whose trapezoid means are the 1 s means
        p[i + 1] = 2.0 * m - p[i]
    ch["measured_power_w"] = p
    return mission


def test_calibration_recovers_known_parameters_within_the_reported_uncertainty(tmp_path):
    truth = load_vehicle("ztbus-19m")
    mission = made_mission(truth, noise_kw=3.0)
    start = replace_path(replace_path(truth, FREE[0], 0.0104), FREE[1], 2800.0)   # +30 %, -30 %
    cal = calibrate(mission, start, FREE, train_fraction=1.0)
    true = np.array([float(np.asarray(get_path(truth, f))) for f in FREE])
    assert np.all(cal.std > 0)
    assert np.all(np.abs(cal.value - true) < 3.0 * cal.std), (cal.value, true, cal.std)
    assert np.all(cal.std / true < 0.1)                       # and the data do pin them down
    assert cal.rmse_train_kw == pytest.approx(3.0, rel=0.15)  # the residual is the added noise
    # the written vehicle file and noise spec
    sources = {r["name"]: r["source"] for r in parameter_table("ztbus-19m")}
    cal = calibrate(mission, start, FREE, train_fraction=0.5)
    out = write_calibration(cal, mission, sources, tmp_path, "ztbus-19m")
    fitted = load_vehicle(tmp_path / "vehicle.toml")
    assert float(np.asarray(get_path(fitted, FREE[0]))) == pytest.approx(cal.value[0], rel=1e-6)
    spec = load_spec(tmp_path / "noise_spec.toml")
    assert len(spec.factor_names) == 2
    saved = json.loads((tmp_path / "calibration.json").read_text())
    assert abs(saved["held_back"]["rel_error"]) < 0.03          # the held-back half, predicted
    assert (tmp_path / "held_back" / "power.png").is_file()
    assert out["held_back"]["start_s"] == pytest.approx(cal.train_end_s)


def test_bad_free_parameters_are_named():
    with pytest.raises(CalibrationError, match="unknown parameter 'vehicle.rolling'"):
        check_free(["vehicle.rolling"])
    with pytest.raises(CalibrationError, match="whole count"):
        check_free(["motor.count"])
    with pytest.raises(CalibrationError, match="table"):
        check_free(["inverter.efficiency"])


def test_a_training_part_that_is_not_ok_is_refused_and_a_fit_that_fails_the_mission_is_not_written(tmp_path):
    """A bus that cannot drive the training part (off the wire with an almost empty pack: it stops at the BMS
    floor) is not fitted; a fitted bus that does not do the whole mission writes no vehicle file."""
    truth = load_vehicle("ztbus-19m")
    mission = made_mission(truth, noise_kw=1.0)
    off = {**mission.channels, "grid_available": np.zeros(mission.time_s.size)}
    empty = replace_path(replace_path(truth, "battery.cell_capacity_ah", 0.2), "battery.initial_soc", 0.1)
    with pytest.raises(CalibrationError, match="training part .* status .*incomplete.* not ok"):
        calibrate(Cycle("made", mission.time_s, mission.speed_mps, mission.grade_distance_m, mission.grade,
                        channels=off), empty, FREE, train_fraction=0.5)
    cal = calibrate(mission, truth, FREE, train_fraction=0.5, max_evaluations=2)
    assert cal.train_status == "ok"
    broken = type(cal)(**{**cal.__dict__, "params": empty})
    with pytest.raises(CalibrationError, match="does not do the whole mission.*nothing written"):
        write_calibration(broken, Cycle("made", mission.time_s, mission.speed_mps, mission.grade_distance_m,
                                        mission.grade, channels=off), {}, tmp_path / "out", "ztbus-19m")
    assert not (tmp_path / "out" / "vehicle.toml").exists()
