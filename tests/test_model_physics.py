"""The dynamic model against closed forms, invariants and the paper's Table 1.

Each test states the physics it checks; the reference values are computed
independently here (NumPy/SciPy re-derivations of the equations), never
copied from a model run.
"""

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.cycles.core import Cycle, flat_grade
from ebus_mc.model import SimConfig
from ebus_mc.params import get_path, load_params


def make_cycle(t, v, name="test", grade=None, aux=None, coast=None):
    gx, g = flat_grade() if grade is None else grade
    return Cycle(name, np.asarray(t, float), np.asarray(v, float), np.asarray(gx, float), np.asarray(g, float),
                 aux_power_w=None if aux is None else np.asarray(aux, float),
                 coast=None if coast is None else np.asarray(coast, bool))


def cruise_cycle(v0=8.0, ramp=16.0, hold=120.0):
    t = np.arange(0.0, ramp + hold + 0.05, 0.1)
    v = np.interp(t, [0.0, ramp], [0.0, v0])
    return make_cycle(t, v, "cruise")


def pf(p, path):
    return float(np.asarray(get_path(p, path)))


def inverter_efficiency(p, torque, omega):
    """The inverter loss model re-derived: eta = P_el / (P_el + P0 + a I + b I^2 + c / omega) at the clipped
    operating point, I = T / k_t, P_el = T omega + 3/2 R_s I^2 (physics/inverter.py, nominal.toml)."""
    t = min(max(abs(torque), pf(p, "inverter.torque_min_nm")), pf(p, "inverter.torque_max_nm"))
    w = min(max(abs(omega), pf(p, "inverter.speed_min_rad_s")), pf(p, "inverter.speed_max_rad_s"))
    i = t / (1.5 * pf(p, "motor.pole_pairs") * pf(p, "motor.magnet_flux_vs"))
    p_el = t * w + 1.5 * pf(p, "motor.stator_resistance_ohm") * i * i
    loss = (pf(p, "inverter.loss_constant_w") + pf(p, "inverter.loss_linear_w_per_a") * i
            + pf(p, "inverter.loss_quadratic_ohm") * i * i + pf(p, "inverter.loss_speed_w_rad_s") / w)
    return p_el / (p_el + loss)


def test_constant_speed_matches_closed_form_road_load():
    """Flat road at 8 m/s (below base speed): battery power and voltage equal the road load carried
    through gear, copper, inverter map and the battery's total resistance (eqs 1-10, 13-15)."""
    p = load_params()
    v0 = 8.0
    _, tr = model.run(cruise_cycle(v0), p, SimConfig(), trace=True)
    steady = tr[(tr.time_s > 60) & (tr.time_s < 130)]
    assert np.all(np.abs(steady.speed_kmh - 3.6 * v0) < 0.01)

    m, g, fr = pf(p, "vehicle.mass_kg"), pf(p, "vehicle.gravity_mps2"), pf(p, "vehicle.rolling_resistance")
    rho = pf(p, "environment.air_pressure_pa") / (pf(p, "environment.air_gas_constant")
                                                 * (pf(p, "environment.ambient_temperature_c") + 273.15))
    f_road = fr * m * g + 0.5 * pf(p, "vehicle.drag_coefficient") * rho * pf(p, "vehicle.frontal_area_m2") * v0**2
    gear = pf(p, "vehicle.gear_ratio") / pf(p, "vehicle.tyre_radius_m")
    omega = v0 * gear
    torque = f_road / (gear * pf(p, "vehicle.gear_efficiency"))
    kt = 1.5 * pf(p, "motor.pole_pairs") * pf(p, "motor.magnet_flux_vs")
    i_q = torque / kt
    p_ac = torque * omega + 1.5 * pf(p, "motor.stator_resistance_ohm") * i_q**2
    eta = inverter_efficiency(p, torque, omega)
    p_term = p_ac / eta + pf(p, "auxiliary.constant_power_w")
    # 2e-3: the closed form neglects the speed PI's residual and the (tiny) i_d; float32 run
    np.testing.assert_allclose(steady.battery_power_kw.mean() * 1e3, p_term, rtol=2e-3)
    assert np.allclose(steady.motor_torque_nm, torque, rtol=2e-3)

    # battery: u_b = u_oc - (R_ss + R_tau) i in steady state, P = u_b i
    soc = float(steady.soc.iloc[-1])
    c = np.asarray(p.battery.ocv_coefficients, float)
    ocv = pf(p, "battery.cells_series") * np.polyval(c[::-1], 1.0 - soc)
    r_int = pf(p, "battery.cell_resistance_ohm") * pf(p, "battery.cells_series") / pf(p, "battery.cells_parallel")
    i_b = (ocv - math.sqrt(ocv**2 - 4 * r_int * p_term)) / (2 * r_int)
    np.testing.assert_allclose(float(steady.battery_current_a.iloc[-1]), i_b, rtol=2e-3)
    np.testing.assert_allclose(float(steady.battery_voltage_v.iloc[-1]), ocv - r_int * i_b, rtol=1e-4)


def test_coast_down_follows_road_load_ode():
    """With the driver off, m_eq dv/dt = -(f_r m g + k v^2): v(t) = sqrt(a/b) tan(atan(v0 sqrt(b/a)) - sqrt(ab) t)."""
    p = load_params()
    t = np.arange(0.0, 90.0, 0.1)
    v = np.interp(t, [0, 20, 30], [0, 15, 15])
    coast = t >= 30.0
    cyc = make_cycle(t, v, "coast", coast=coast)
    _, tr = model.run(cyc, p, SimConfig(), trace=True)
    m, g = pf(p, "vehicle.mass_kg"), pf(p, "vehicle.gravity_mps2")
    gear = pf(p, "vehicle.gear_ratio") / pf(p, "vehicle.tyre_radius_m")
    m_eq = m + pf(p, "vehicle.inertia_kgm2") * gear**2
    rho = pf(p, "environment.air_pressure_pa") / (pf(p, "environment.air_gas_constant") * (5.0 + 273.15))
    k = 0.5 * pf(p, "vehicle.drag_coefficient") * rho * pf(p, "vehicle.frontal_area_m2")
    a, b = pf(p, "vehicle.rolling_resistance") * m * g / m_eq, k / m_eq
    # start the comparison 1 s into the coast, once the force filter (50 ms) and currents have decayed
    t0 = 31.0
    v0 = float(tr.loc[np.isclose(tr.time_s, t0), "speed_kmh"].iloc[0]) / 3.6
    later = tr[(tr.time_s > t0) & (tr.time_s <= 85.0)]
    tt = later.time_s.to_numpy() - t0
    expected = math.sqrt(a / b) * np.tan(np.arctan(v0 * math.sqrt(b / a)) - math.sqrt(a * b) * tt)
    # 2e-3: explicit Euler at 10 ms on a ~100 s time constant, plus the 1 s start-point sampling
    np.testing.assert_allclose(later.speed_kmh.to_numpy() / 3.6, expected, rtol=2e-3, atol=2e-3)
    assert expected[-1] < 0.8 * v0  # the test covers a real slow-down


def test_battery_current_step_is_rc_exponential():
    """A step of auxiliary load at standstill: the terminal voltage falls by R_ss i at once, then by
    R_tau i (1 - exp(-t/tau)), tau = R_tau C_tau (eqs 6, 9, 10)."""
    p = load_params()
    dt = 0.0005
    t = np.arange(0.0, 0.2 + 1e-9, 0.001)
    aux = np.where(t >= 0.1, 20000.0, 300.0)
    cyc = make_cycle(t, np.zeros_like(t), "step", aux=aux)
    cfg = SimConfig(dt=dt, trace_dt=dt, integrator="semi-implicit")
    _, tr = model.run(cyc, p, cfg, trace=True)
    n_s, n_p = pf(p, "battery.cells_series"), pf(p, "battery.cells_parallel")
    r_cell, frac = pf(p, "battery.cell_resistance_ohm"), pf(p, "battery.transient_resistance_fraction")
    r_tau = frac * r_cell * n_s / n_p
    tau = r_tau * pf(p, "battery.cell_capacitance_f") * n_p / n_s
    after = tr[(tr.time_s > 0.1 + 2 * dt) & (tr.time_s < 0.1 + 8 * tau)]
    final = float(tr.battery_voltage_v.iloc[-1])
    i_final = float(tr.battery_current_a.iloc[-1])
    excess = after.battery_voltage_v.to_numpy() - final
    # the slow part decays like exp(-t/tau): fit the log-slope
    slope = np.polyfit(after.time_s.to_numpy(), np.log(excess), 1)[0]
    # 3 %: the load is constant power, not constant current, so the current drifts while u_b settles
    np.testing.assert_allclose(-1.0 / slope, tau, rtol=0.03)
    # amplitude of the transient is R_tau i
    amp = excess[0] / math.exp(-(after.time_s.iloc[0] - 0.1) / tau)
    np.testing.assert_allclose(amp, r_tau * i_final, rtol=0.05)


def test_energy_balance_on_real_stop_and_go_cycle(shared_cycles):
    from ebus_mc.cycles.io import load_cycle

    s, tr = model.run(load_cycle(shared_cycles / "CYC_OCC.csv"), load_params(), trace=True)
    assert abs(s["energy_balance_residual"]) < 1e-3
    assert s["speed_rmse_kmh"] < 0.5  # paper: 0.095 km/h on its route
    assert tr.speed_kmh.min() >= 0.0


def test_energy_balance_and_tracking_on_reference_cycle():
    from ebus_mc.cycles.io import load_cycle

    s, tr = model.run(load_cycle("reference"), load_params(), trace=True)
    assert abs(s["energy_balance_residual"]) < 1e-3
    assert s["speed_rmse_kmh"] < 0.5
    assert tr.speed_kmh.min() >= 0.0
    # the loss breakdown adds up to the battery's net energy (sinks vs the terminal)
    sinks = sum(s[k] for k in ("loss_rolling_kwh", "loss_aero_kwh", "grade_energy_kwh", "loss_copper_kwh",
                               "loss_inverter_kwh", "loss_gear_kwh", "loss_brake_kwh", "aux_energy_kwh"))
    np.testing.assert_allclose(sinks + s["kinetic_energy_end_kwh"], s["net_battery_energy_kwh"], rtol=2e-3)


def test_speed_never_negative_and_hill_is_held():
    """A stop on a 15 % hill: forward motion only, the bus holds and restarts."""
    t = np.arange(0.0, 80.0, 0.1)
    v = np.interp(t, [0, 10, 20, 30, 40, 50, 60], [0, 8, 8, 0, 0, 8, 8])
    grade = (np.array([0.0, 50.0, 60.0, 5000.0]), np.array([0.0, 0.0, 0.15, 0.15]))
    _, tr = model.run(make_cycle(t, v, "hill", grade=grade), load_params(), trace=True)
    assert tr.speed_kmh.min() >= 0.0
    assert tr.loc[(tr.time_s > 33) & (tr.time_s < 40), "speed_kmh"].max() < 0.2
    # the restart asks 0.8 m/s2 up 15 %: 29 kN, at the motor's phase-current cap (2011 N m, 29.4 kN at the
    # wheels), so the bus lags the command by a few seconds and then catches up
    assert tr.loc[tr.time_s > 58, "speed_kmh"].min() > 25.0


def test_regen_thresholds_table1_function():
    """Table 1's conditions, with the speed condition blended linearly from 4 km/h (off) to 5 km/h (full)."""
    from ebus_mc.physics.braking import regen_blend

    p = load_params()
    b = p.braking
    share = lambda soc, v_kmh, dec: float(regen_blend(b, soc, v_kmh / 3.6, dec))
    assert share(0.89, 30, 1.0) == 1.0
    assert share(0.905, 30, 1.0) == 0.0   # SOC above 90 %
    assert share(0.89, 3.9, 1.0) == 0.0   # below 4 km/h
    assert share(0.89, 4.5, 1.0) == pytest.approx(0.5, abs=1e-5)
    assert share(0.89, 5.1, 1.0) == 1.0
    assert share(0.89, 30, 4.1) == 0.0    # harder than 4 m/s2
    assert share(0.89, 30, 3.9) == 1.0


def decel_cycle(decel, v0=11.0):
    t_stop = 20 + v0 / decel
    t = np.arange(0.0, t_stop + 10, 0.05)
    v = np.interp(t, [0, 10, 20, t_stop], [0, v0, v0, 0])
    return make_cycle(t, v, f"decel{decel}")


def test_regen_switches_off_at_table1_thresholds():
    fine = SimConfig(trace_dt=0.1)
    s, tr = model.run(decel_cycle(1.5), load_params(), fine, trace=True)
    assert s["regen_energy_kwh"] > 0.05
    # regenerative (negative) battery power only while faster than 4 km/h (plus the 1 trace-step of lag)
    charging = tr[tr.battery_power_kw < -1.0]
    assert charging.speed_kmh.min() > 4.0 - 0.2
    # SOC above 90 %: no regeneration at all
    s_full, _ = model.run(decel_cycle(1.5), load_params(overrides={"battery.initial_soc": 0.95}), fine)
    assert s_full["regen_energy_kwh"] < 1e-4
    assert s_full["loss_brake_kwh"] > 0.9 * (s["loss_brake_kwh"] + s["regen_energy_kwh"])
    # deceleration demand above 4 m/s2: mechanical brakes only during that stop
    s_hard, tr_hard = model.run(decel_cycle(4.5), load_params(), fine, trace=True)
    t_stop = 20 + 11.0 / 4.5
    during = tr_hard[(tr_hard.time_s > 20.3) & (tr_hard.time_s < t_stop - 0.1)]
    assert during.battery_power_kw.min() > 0.0  # only aux load: no charging while braking at 4.5 m/s2
    assert s_hard["regen_energy_kwh"] < 0.02 * s["regen_energy_kwh"]
    assert s_hard["loss_brake_kwh"] > 0.1


def _default_and_rk4_1ms(cycle_name: str, seconds: float):
    """Scalars of the default integrator and of RK4 at 1 ms on the first ``seconds`` of a built-in cycle."""
    from ebus_mc.bench import cycle_of_duration
    from ebus_mc.cycles.io import load_cycle

    cyc = cycle_of_duration(load_cycle(cycle_name), seconds)
    s_def, _ = model.run(cyc, load_params(), SimConfig())
    s_rk4, _ = model.run(cyc, load_params(), SimConfig(dt=0.001, integrator="rk4"))
    return s_def, s_rk4


def test_default_integrator_matches_rk4_1ms():
    """The default (semi-implicit, 20 ms) within 0.5 % of RK4 at 1 ms on net energy, on the first
    600 s of the reference cycle (stops, hills, aux trace)."""
    s_def, s_rk4 = _default_and_rk4_1ms("reference", 600.0)
    rel = abs(s_def["net_battery_energy_kwh"] / s_rk4["net_battery_energy_kwh"] - 1.0)
    assert rel < 0.005, rel


def test_default_integrator_matches_rk4_at_the_voltage_limit():
    """Where the phase voltage saturates (field weakening under full load, the worst cycle's first
    climbs at ~40 km/h) the default must still follow RK4 at 1 ms: energy to 0.05 %, peak power to 0.5 %.
    Tolerances: 10x the whole worst cycle's measured gap in energy (+0.005 %) and 2x in peak power
    (-0.26 %; benchmarks/step_study.py). Taking the saturated voltage direction from the unsaturated
    solution instead failed this, with peak power ~2 % high at every step size."""
    s_def, s_rk4 = _default_and_rk4_1ms("worst", 300.0)
    energy = abs(s_def["net_battery_energy_kwh"] / s_rk4["net_battery_energy_kwh"] - 1.0)
    peak = abs(s_def["peak_power_kw"] / s_rk4["peak_power_kw"] - 1.0)
    assert energy < 5e-4 and peak < 5e-3, (energy, peak)


ORDER_SCRIPT = textwrap.dedent('''
    import json, numpy as np
    import jax
    jax.config.update("jax_enable_x64", True)
    from ebus_mc import model
    from ebus_mc.cycles.core import Cycle, flat_grade
    from ebus_mc.params import load_params
    # smooth right-hand side: a flat tabulated efficiency map (the loss model's lookup is clipped at the
    # map's edges, a kink), no rate-limit clipping
    p = load_params(overrides={"inverter.torque_grid_nm": [0.0, 2100.0], "inverter.speed_grid_rad_s": [0.0, 450.0],
                               "inverter.efficiency": np.full((2, 2), 0.95).tolist(),
                               "control.force_rate_limit_n_per_s": 1e9})
    t = np.array([0.0, 4.0]); v = np.array([8.0, 8.0])
    gx, g = flat_grade()
    cyc = Cycle("smooth", t, v, gx, g + 0.02)
    out = {}
    for dt in (0.001, 0.0005, 0.00025, 0.000125, 0.0000625):
        s, _ = model.run(cyc, p, model.SimConfig(dt=dt, integrator="rk4", trace_dt=1.0))
        out[dt] = [s["net_battery_energy_kwh"], s["distance_km"], s["final_soc"]]
    print(json.dumps(out))
''')


def test_rk4_convergence_order_is_four():
    """Measured order of RK4 as dt halves (float64, smooth closed-loop transient: the bus starts at
    8 m/s with zero torque on a 2 % grade, the force lag, currents and battery RC all move)."""
    env = dict(os.environ, JAX_ENABLE_X64="1")
    res = subprocess.run([sys.executable, "-c", ORDER_SCRIPT], capture_output=True, text=True, env=env,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    import json

    out = {float(k): np.array(v) for k, v in json.loads(res.stdout.strip().splitlines()[-1]).items()}
    dts = sorted(out, reverse=True)
    # errors against the finest run; order = log2(e(h) / e(h/2))
    ref = out[dts[-1]]
    errors = [np.abs(out[h] - ref) for h in dts[:-1]]
    orders = [np.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 2)]
    energy_orders = [o[0] for o in orders]
    # the coarsest step (h * 1257/s = 1.26) is still pre-asymptotic (measured 4.8); the finer pair ~4.3
    assert all(3.5 < o < 5.0 for o in energy_orders), energy_orders
    assert 3.6 < energy_orders[-1] < 4.5, energy_orders


def test_every_shared_cycle_loads_and_simulates(shared_cycles):
    """The public bus cycles (flat ADVISOR cycles and the VECTO mission with grade): finite results,
    a closed energy balance, the command followed, the commanded distance driven."""
    from ebus_mc.cycles.io import load_cycle

    files = sorted(shared_cycles.glob("*.csv"))
    assert len(files) >= 8
    for path in files:
        cyc = load_cycle(path)
        s, _ = model.run(cyc, load_params())
        assert all(np.isfinite(v) for v in s.values()), path.name
        assert abs(s["energy_balance_residual"]) < 1e-3, (path.name, s["energy_balance_residual"])
        assert s["speed_rmse_kmh"] < 1.0, (path.name, s["speed_rmse_kmh"])
        # New York Bus asks up to 2.77 m/s2, more than 207 kW give a 12.6 t bus at speed: it falls 1.1 %
        # behind (measured); the others within 0.05 %
        assert s["distance_km"] == pytest.approx(cyc.distance_m / 1000.0, rel=0.02), path.name
        assert 0.3 < s["energy_per_km_kwh"] < 3.0, (path.name, s["energy_per_km_kwh"])


def test_hill_given_by_position_is_met_where_the_bus_is():
    """A 6 % hill from 1000 m to 1200 m. Driven at 40 km/h and at 20 km/h, the bus reaches it at different
    times, but both runs climb it between the same positions: grade is looked up at the simulated position."""
    grade = (np.array([0.0, 999.0, 1000.0, 1200.0, 1201.0, 5000.0]), np.array([0.0, 0.0, 0.06, 0.06, 0.0, 0.0]))
    for v_kmh in (40.0, 20.0):
        t_end = 10 + 1500.0 / (v_kmh / 3.6)
        t = np.arange(0.0, t_end, 0.5)
        v = np.interp(t, [0, 10, t_end], [0, v_kmh / 3.6, v_kmh / 3.6])
        _, tr = model.run(make_cycle(t, v, f"hill{v_kmh:.0f}", grade=grade), load_params(), trace=True)
        rising = tr[np.gradient(tr.elevation_m.to_numpy()) > 0.01]
        assert rising.position_m.min() == pytest.approx(1000.0, abs=v_kmh / 3.6 + 1.0)
        assert rising.position_m.max() == pytest.approx(1200.0, abs=v_kmh / 3.6 + 1.0)
        assert tr.elevation_m.iloc[-1] == pytest.approx(0.06 * 200.0, rel=0.02)
        # the climb costs battery power: higher while on the hill than before it, at the same speed
        on_hill = tr[(tr.position_m > 1020) & (tr.position_m < 1180)].battery_power_kw.mean()
        before = tr[(tr.position_m > 700) & (tr.position_m < 950)].battery_power_kw.mean()
        m_g_sin_v = 12400 * 9.81 * 0.06 / math.sqrt(1 + 0.06**2) * v_kmh / 3.6 / 1000.0
        assert on_hill - before > 0.9 * m_g_sin_v
