"""Inputs that change during a run (payload, ambient temperature, grid supply), the overhead-line supply and
the equivalent of several traction motors, against closed forms and against the constant-parameter path."""

import dataclasses

import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.cycles.core import Cycle, flat_grade
from ebus_mc.model import SimConfig
from ebus_mc.params import get_path, load_params, load_vehicle, replace_path

KWH = 3.6e6


def cycle(t, v, **channels):
    gx, g = flat_grade()
    t = np.asarray(t, float)
    ch = {k: np.broadcast_to(np.asarray(x, float), t.shape).copy() for k, x in channels.items()} or None
    return Cycle("varying", t, np.asarray(v, float), gx, g, channels=ch)


def trip(hold=40.0, v0=8.0):
    """Accelerate to v0, cruise, stop; then the same again (a stop in the middle)."""
    t = np.arange(0.0, 2 * (hold + 20.0) + 0.05, 0.1)
    one = lambda tt: np.interp(tt, [0.0, 8.0, 8.0 + hold, 16.0 + hold, hold + 20.0], [0.0, v0, v0, 0.0, 0.0])
    v = np.where(t < hold + 20.0, one(t), one(t - hold - 20.0))
    return t, v


def pf(p, path):
    return float(np.asarray(get_path(p, path)))


def test_passenger_channel_equals_the_constant_payload_and_rolling_loss_scales_with_mass():
    t, v = trip()
    p = load_params()
    const, _ = model.run(cycle(t, v), replace_path(p, "vehicle.passengers", 40.0))
    chan, _ = model.run(cycle(t, v, passengers=40.0), p)
    assert chan["energy_per_km_kwh"] == pytest.approx(const["energy_per_km_kwh"], rel=1e-5)
    empty, _ = model.run(cycle(t, v), p)
    m0 = pf(p, "vehicle.mass_kg")
    m1 = m0 + 40 * pf(p, "vehicle.passenger_mass_kg")
    assert const["loss_rolling_kwh"] / empty["loss_rolling_kwh"] == pytest.approx(m1 / m0, rel=2e-3)
    # boarding at the middle stop: the second half carries the payload, the first does not
    pax = np.where(t < 60.0, 0.0, 40.0)
    mixed, _ = model.run(cycle(t, v, passengers=pax), p)
    assert mixed["loss_rolling_kwh"] == pytest.approx(0.5 * (const["loss_rolling_kwh"] + empty["loss_rolling_kwh"]),
                                                      rel=2e-3)
    assert abs(mixed["energy_balance_residual"]) < 1e-4


def test_ambient_channel_drives_hvac_and_air_density_step_by_step():
    t, v = trip()
    # electric heating (paper-2018's own heater is fuel-fired, which would leave the aux power constant)
    p = load_params(overrides={"auxiliary.heating_electric_share": 1.0})
    const, _ = model.run(cycle(t, v), replace_path(p, "environment.ambient_temperature_c", 0.0))
    chan, _ = model.run(cycle(t, v, ambient_temperature_c=0.0), p)
    assert chan["energy_per_km_kwh"] == pytest.approx(const["energy_per_km_kwh"], rel=1e-5)
    # the HVAC relation: P = max(P0 + H(T) - H(T_ref), min(P0, P_base)), H = Q / COP below 18 C, T_ref = 5 C
    h = lambda temp: (pf(p, "auxiliary.heating_w_per_k") * max(pf(p, "auxiliary.comfort_heating_c") - temp, 0.0)
                      / pf(p, "auxiliary.heating_cop"))
    p0 = pf(p, "auxiliary.constant_power_w")
    aux = lambda temp: max(p0 + h(temp) - h(pf(p, "auxiliary.hvac_reference_temperature_c")),
                           min(p0, pf(p, "auxiliary.base_power_w")))
    temp = np.where(t < 60.0, 0.0, 20.0)
    mixed, _ = model.run(cycle(t, v, ambient_temperature_c=temp), p)
    duration = mixed["duration_s"]
    assert mixed["aux_energy_kwh"] == pytest.approx(0.5 * (aux(0.0) + aux(20.0)) * duration / KWH, rel=2e-3)
    warm, _ = model.run(cycle(t, v), replace_path(p, "environment.ambient_temperature_c", 20.0))
    # eq 5: aero loss scales with 1/T (K)
    assert const["loss_aero_kwh"] / warm["loss_aero_kwh"] == pytest.approx(293.15 / 273.15, rel=2e-3)


def test_on_the_wire_the_line_supplies_the_dc_link():
    """Cruise on the wire: P = (E - R i) i, line energy E int i, loss R int i^2; the battery is idle."""
    t = np.arange(0.0, 120.05, 0.1)
    v = np.interp(t, [0.0, 10.0], [0.0, 8.0])
    p = load_vehicle("ztbus-19m")
    s, tr = model.run(cycle(t, v, grid_available=1.0), p, SimConfig(), trace=True)
    assert s["final_soc"] == pytest.approx(pf(p, "battery.initial_soc"), abs=1e-6)
    steady = tr[(tr.time_s > 60) & (tr.time_s < 115)]
    e, r = pf(p, "supply.grid_voltage_v"), pf(p, "supply.grid_resistance_ohm")
    power = 1000.0 * steady.battery_power_kw.to_numpy()
    i = (e - np.sqrt(e * e - 4 * r * power)) / (2 * r)
    np.testing.assert_allclose(steady.battery_voltage_v.to_numpy(), e - r * i, rtol=1e-4)
    assert s["line_energy_kwh"] == pytest.approx(s["net_battery_energy_kwh"] + s["loss_line_kwh"], rel=1e-4)
    assert s["loss_battery_kwh"] < 1e-6 and abs(s["energy_balance_residual"]) < 1e-4
    off, _ = model.run(cycle(t, v, grid_available=0.0), p)
    assert off["final_soc"] < pf(p, "battery.initial_soc") - 1e-4 and off["line_energy_kwh"] == 0.0


def test_on_the_wire_a_full_battery_does_not_stop_regeneration():
    t, v = trip()
    p = replace_path(load_vehicle("ztbus-19m"), "battery.initial_soc", 0.95)   # above Table 1's 90 %
    on, _ = model.run(cycle(t, v, grid_available=1.0), p)
    off, _ = model.run(cycle(t, v, grid_available=0.0), p)
    assert on["regen_energy_kwh"] > 0.05 and off["regen_energy_kwh"] < 1e-6
    assert off["loss_brake_kwh"] > on["loss_brake_kwh"] + 0.05


def test_two_motors_share_the_torque_closed_form_copper_loss():
    """Two identical motors below base speed (i_d = 0): each carries half the torque, so the copper loss is
    2 x 3/2 R (T/2 / k_t)^2, half that of one motor carrying T."""
    t = np.arange(0.0, 100.05, 0.1)
    v = np.interp(t, [0.0, 10.0], [0.0, 6.0])
    p = load_vehicle("ztbus-19m")
    two, tr = model.run(cycle(t, v, grid_available=1.0), p, SimConfig(), trace=True)
    kt = 1.5 * pf(p, "motor.pole_pairs") * pf(p, "motor.magnet_flux_vs")
    torque = tr.motor_torque_nm.to_numpy()                  # the motors' total shaft torque, 1 s blocks
    closed = np.sum(2 * 1.5 * pf(p, "motor.stator_resistance_ohm") * (0.5 * torque / kt) ** 2) / KWH
    assert two["loss_copper_kwh"] == pytest.approx(closed, rel=0.03)
    one = dataclasses.replace(p, motor=dataclasses.replace(p.motor, count=np.float32(1.0)))
    single, _ = model.run(cycle(t, v, grid_available=1.0), one)
    assert single["loss_rolling_kwh"] == pytest.approx(two["loss_rolling_kwh"], rel=1e-4)   # same road load
    assert single["loss_copper_kwh"] / two["loss_copper_kwh"] == pytest.approx(2.0, rel=0.02)
