"""Table 4's battery and environment factors act as physics says, away from their nominal values; a run that
does not cover its cycle is flagged; every loss term is >= 0."""

import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.cycles.io import load_cycle
from ebus_mc.runs import engine
from ebus_mc.params import load_params
from physics_reference import make_cycle, pf

LOSSES = ("aux_energy_kwh", "loss_inverter_kwh", "loss_copper_kwh", "loss_gear_kwh", "loss_rolling_kwh",
          "loss_aero_kwh", "loss_brake_kwh", "loss_battery_kwh")


def stop_and_go(n=3, v_kmh=30.0):
    """n stops of 30 km/h with moderate acceleration: nothing limits the bus, so every variant drives the
    same distance."""
    v0 = v_kmh / 3.6
    knots_t, knots_v = [0.0], [0.0]
    for _ in range(n):
        t = knots_t[-1]
        knots_t += [t + 10.0, t + 40.0, t + 52.0, t + 62.0]
        knots_v += [v0, v0, 0.0, 0.0]
    t = np.arange(0.0, knots_t[-1] + 0.01, 0.1)
    return make_cycle(t, np.interp(t, knots_t, knots_v), "stop-and-go")


def _run(overrides=None, cycle=None):
    p = load_params(overrides=overrides or {})
    s, _ = model.run(cycle or stop_and_go(), p)
    return s, p


def test_cold_battery_costs_cell_energy_and_soc_on_the_same_distance():
    nominal, _ = _run()
    cold, p = _run({"battery.temperature_c": -10.0})
    assert cold["distance_km"] == pytest.approx(nominal["distance_km"], rel=1e-3)
    assert engine.run_status(cold, p) == "ok"
    assert cold["loss_battery_kwh"] > 1.5 * nominal["loss_battery_kwh"]  # R_int(-10 C) = 2.1 R_int(20 C)
    assert cold["cell_energy_per_km_kwh"] > nominal["cell_energy_per_km_kwh"]
    assert 0.89 - cold["final_soc"] > 0.89 - nominal["final_soc"]
    assert cold["pack_energy_used_kwh"] > nominal["pack_energy_used_kwh"]
    warm, _ = _run({"battery.temperature_c": 40.0})
    assert warm["cell_energy_per_km_kwh"] < nominal["cell_energy_per_km_kwh"]


def test_battery_age_fades_capacity_by_f1():
    """Eq 12: at N = N_nom / 2 the capacity is 90 %: the same charge is a SOC drop 1 / 0.9 times larger."""
    nominal, p = _run()
    aged, _ = _run({"battery.age_cycles": 0.5 * pf(p, "battery.nominal_cycles")})
    drop = lambda s: 0.89 - s["final_soc"]
    assert drop(aged) == pytest.approx(drop(nominal) / 0.9, rel=2e-3)
    assert aged["pack_energy_used_kwh"] == pytest.approx(nominal["pack_energy_used_kwh"], rel=2e-3)


def test_one_string_pack_loses_more_and_drops_soc_more_than_twice_as_fast():
    """Half the capacity doubles the SOC drop of the same charge; twice the resistance draws more charge."""
    nominal, _ = _run()
    single, _ = _run({"battery.cells_parallel": 1.0})
    assert single["loss_battery_kwh"] > 1.8 * nominal["loss_battery_kwh"]
    assert 0.89 - single["final_soc"] > 2.0 * (0.89 - nominal["final_soc"])
    assert single["cell_energy_per_km_kwh"] > nominal["cell_energy_per_km_kwh"]


def test_pack_energy_used_is_the_cells_energy():
    """Two computations: the OCV integrated over the SOC drop, and u_oc i_b integrated over time."""
    s, _ = _run()
    assert s["pack_energy_used_kwh"] == pytest.approx(s["cell_energy_kwh"], rel=1e-3)
    assert s["cell_energy_per_km_kwh"] > s["energy_per_km_kwh"]


def test_headwind_sign():
    """Cruise at 8 m/s: aero loss scales as (v + v_hw)^2, a headwind costs, a tailwind saves."""
    t = np.arange(0.0, 200.0, 0.5)
    cyc = make_cycle(t, np.interp(t, [0.0, 16.0], [0.0, 8.0]), "cruise")
    calm, _ = _run(cycle=cyc)
    head, _ = _run({"environment.headwind_mps": 4.0}, cycle=cyc)
    tail, _ = _run({"environment.headwind_mps": -4.0}, cycle=cyc)
    assert head["loss_aero_kwh"] > calm["loss_aero_kwh"] > tail["loss_aero_kwh"]
    # over the 184 s hold the ratio is (12/8)^2 and (4/8)^2; the 16 s ramp dilutes it a little
    assert head["loss_aero_kwh"] / calm["loss_aero_kwh"] == pytest.approx(2.25, rel=0.05)
    assert tail["loss_aero_kwh"] / calm["loss_aero_kwh"] == pytest.approx(0.25, rel=0.1)
    assert head["energy_per_km_kwh"] > calm["energy_per_km_kwh"] > tail["energy_per_km_kwh"]


def test_run_cut_short_by_derating_is_flagged_incomplete():
    """A weak battery (8x resistance) cannot give the power a 1 m/s2 start to 50 km/h needs: the derated bus
    falls behind and covers less distance; the run is flagged, not reported as a lower consumption."""
    t = np.arange(0.0, 120.0, 0.1)
    cyc = make_cycle(t, np.interp(t, [0.0, 14.0, 60.0, 72.0, 80.0, 94.0, 120.0],
                                  [0.0, 50 / 3.6, 50 / 3.6, 0.0, 0.0, 50 / 3.6, 50 / 3.6]), "brisk")
    ok, p = _run(cycle=cyc)
    assert engine.run_status(ok, p) == "ok"
    weak, pw = _run({"battery.cell_resistance_ohm": 0.02}, cycle=cyc)
    assert weak["distance_km"] < 0.995 * weak["cycle_distance_km"]
    assert "incomplete" in engine.run_status(weak, pw).split(";")


@pytest.mark.parametrize("cycle", ["reference", "best", "worst"])
def test_every_loss_term_is_nonnegative(cycle):
    s, _ = model.run(load_cycle(cycle), load_params())
    for k in LOSSES:
        assert s[k] >= 0.0, (cycle, k, s[k])
    assert s["distance_km"] == pytest.approx(s["cycle_distance_km"], rel=0.005)
