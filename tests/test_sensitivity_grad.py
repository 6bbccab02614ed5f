"""Autodiff elasticities: machinery on pure JAX stand-ins for the model, checked analytically and by FD.

The stand-ins take a real BusParams, so the leaf selection, the log-scale
multipliers, the kelvin treatment of temperatures and the batched jvp are the
code the bus model runs through; only ``fn`` differs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebus_mc.params import field_paths, load_params
from ebus_mc.physics.road import air_density
from ebus_mc.sensitivity import (SensitivityError, check_against_finite_differences, continuous_paths,
                                 elasticities, finite_difference_elasticities)

K = 273.15


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def map_params():
    """Nominal with a tabulated inverter map (the nominal bus has the loss model, no map): an array leaf."""
    return load_params(overrides={"inverter.torque_grid_nm": [0.0, 1000.0, 2100.0],
                                  "inverter.speed_grid_rad_s": [0.0, 450.0],
                                  "inverter.efficiency": [[0.9, 0.95], [0.92, 0.97], [0.9, 0.96]]})


def power_law(p):
    """Closed-form elasticities: energy ~ m^0.5 fr T_K^-1 aux^0.25; peak ~ m eta^-2."""
    m, fr = p.vehicle.mass_kg, p.vehicle.rolling_resistance
    t_k = p.environment.ambient_temperature_c + K
    return {
        "energy_per_km_kwh": m**0.5 * fr * t_k**-1.0 * p.auxiliary.scale**0.25,
        "peak_power_kw": m * p.vehicle.gear_efficiency**-2.0,
        "min_soc": p.battery.initial_soc - 1e-6 * m,
    }


def test_continuous_paths_selection(map_params):
    params = map_params
    paths, skipped = continuous_paths(params)
    assert set(paths) | set(skipped) == set(field_paths())
    for count in ("battery.cells_series", "battery.cells_parallel", "motor.pole_pairs"):
        assert skipped[count] == "integer count"
    assert "nominal value 0" in skipped["environment.headwind_mps"]
    assert "array" in skipped["inverter.efficiency"]
    for constant in ("vehicle.gravity_mps2", "environment.air_gas_constant"):  # not ranked beside noise factors
        assert "physical constant" in skipped[constant]
    assert "environment.ambient_temperature_c" in paths and "vehicle.mass_kg" in paths
    with_arrays, _ = continuous_paths(params, include_arrays=True)
    assert "inverter.efficiency" in with_arrays and "battery.ocv_coefficients" in with_arrays


def test_elasticities_match_closed_form(params):
    res = elasticities(power_law, params)
    e = {out: t.set_index("factor")["value"] for out, t in res.tables.items()}
    en = e["energy_per_km_kwh"]
    assert en["vehicle.mass_kg"] == pytest.approx(0.5, rel=1e-5)
    assert en["vehicle.rolling_resistance"] == pytest.approx(1.0, rel=1e-5)
    assert en["environment.ambient_temperature_c"] == pytest.approx(-1.0, rel=1e-5)  # in kelvin
    assert en["auxiliary.scale"] == pytest.approx(0.25, rel=1e-5)
    others = en.drop(["vehicle.mass_kg", "vehicle.rolling_resistance", "environment.ambient_temperature_c",
                      "auxiliary.scale"])
    assert np.all(others.to_numpy() == 0.0)
    assert e["peak_power_kw"]["vehicle.gear_efficiency"] == pytest.approx(-2.0, rel=1e-5)
    soc = 0.89 - 1e-6 * 12400.0
    assert e["min_soc"]["battery.initial_soc"] == pytest.approx(0.89 / soc, rel=1e-4)
    assert e["min_soc"]["vehicle.mass_kg"] == pytest.approx(-1e-6 * 12400.0 / soc, rel=1e-3)
    t = res.tables["energy_per_km_kwh"]
    assert list(t["factor"].head(2)) in (["vehicle.rolling_resistance", "environment.ambient_temperature_c"],
                                         ["environment.ambient_temperature_c", "vehicle.rolling_resistance"])
    row = t.set_index("factor").loc["environment.ambient_temperature_c"]
    # derivative per kelvin = elasticity * y / T_K
    assert row["derivative"] == pytest.approx(-row["output_value"] / (5.0 + K), rel=1e-4)
    assert res.meta["skipped"]["motor.pole_pairs"] == "integer count"


def test_array_leaf_scaled_as_a_whole(map_params):
    params = map_params

    def fn(p):
        level = jnp.mean(p.inverter.efficiency)
        return {"energy_per_km_kwh": 1.0 / level, "peak_power_kw": level**3, "min_soc": p.battery.initial_soc}

    res = elasticities(fn, params, paths=["inverter.efficiency", "battery.initial_soc"])
    e = {o: t.set_index("factor")["value"] for o, t in res.tables.items()}
    assert e["energy_per_km_kwh"]["inverter.efficiency"] == pytest.approx(-1.0, rel=1e-5)
    assert e["peak_power_kw"]["inverter.efficiency"] == pytest.approx(3.0, rel=1e-5)
    assert np.isnan(res.tables["energy_per_km_kwh"].set_index("factor").at["inverter.efficiency", "derivative"])
    with pytest.raises(SensitivityError, match="unknown parameter"):
        elasticities(fn, params, paths=["vehicle.nope"])


def scan_model(p, profile):
    """A vehicle with a speed loop, scanned over a speed profile (the model's structure in miniature)."""
    v_, dt = p.vehicle, 0.1
    m_eq = v_.mass_kg + v_.inertia_kgm2 * (v_.gear_ratio / v_.tyre_radius_m) ** 2
    rho = air_density(p.environment.ambient_temperature_c, p.environment.air_pressure_pa,
                      p.environment.air_gas_constant)
    aero = 0.5 * rho * v_.drag_coefficient * v_.frontal_area_m2
    aux = p.auxiliary.constant_power_w * p.auxiliary.scale

    def step(carry, v_cmd):
        v, e, x = carry
        resist = v_.rolling_resistance * v_.mass_kg * v_.gravity_mps2 * jnp.tanh(v / 0.1) + aero * v * v
        force = m_eq * p.control.speed_bandwidth_rad_s * (v_cmd - v) + resist
        v1 = jnp.maximum(v + dt * (force - resist) / m_eq, 0.0)
        wheel = force * v
        battery = jnp.where(wheel > 0, wheel / v_.gear_efficiency, wheel * v_.gear_efficiency * 0.6) + aux
        return (v1, e + battery * dt, x + 0.5 * dt * (v + v1)), battery

    (_, e, x), power = jax.lax.scan(step, (0.0, 0.0, 0.0), profile)
    return {"energy_per_km_kwh": e / 3.6e6 / (x / 1000.0), "peak_power_kw": jnp.max(power) / 1000.0,
            "min_soc": p.battery.initial_soc - e / (3.6e6 * 2 * 45.0 * 192 * 3.2 / 1000.0)}


def test_scan_model_elasticities_match_central_differences(params):
    t = np.arange(0.0, 80.0, 0.1)
    profile = jnp.asarray(np.interp(t, [0, 15, 50, 65, 80], [0, 12, 12, 0, 0]), jnp.float32)
    res = elasticities(scan_model, params, args=(profile,))
    top = res.tables["energy_per_km_kwh"]
    assert {"vehicle.mass_kg", "vehicle.gear_efficiency", "vehicle.rolling_resistance"} <= set(top["factor"].head(8))
    for output in ("energy_per_km_kwh", "peak_power_kw"):
        check = check_against_finite_differences(res, scan_model, params, output=output, top=6, h=0.01,
                                                 args=(profile,))
        assert (check["rel_error"] < 5e-3).all(), check
    fd = finite_difference_elasticities(scan_model, params, ["vehicle.mass_kg", "environment.ambient_temperature_c"],
                                        h=0.01, args=(profile,))
    ad = res.tables["min_soc"].set_index("factor")["value"]
    assert fd.at["vehicle.mass_kg", "min_soc"] == pytest.approx(ad["vehicle.mass_kg"], rel=5e-3)
    assert fd.at["environment.ambient_temperature_c", "energy_per_km_kwh"] == pytest.approx(
        res.tables["energy_per_km_kwh"].set_index("factor").at["environment.ambient_temperature_c", "value"],
        rel=5e-3)


def test_nonfinite_derivatives_are_reported(params):
    """sqrt(max(x, 0)) clamped at 0 has tangent 0/0: the result says so instead of ranking NaN silently."""

    def fn(p):
        clamped = jnp.sqrt(jnp.maximum(p.vehicle.mass_kg - 1e6, 0.0))
        e = p.vehicle.rolling_resistance * (1.0 + clamped)
        return {"energy_per_km_kwh": e, "peak_power_kw": p.vehicle.mass_kg, "min_soc": p.battery.initial_soc}

    res = elasticities(fn, params, paths=["vehicle.mass_kg", "vehicle.rolling_resistance"])
    assert res.meta["n_nonfinite"] > 0
    assert any("non-finite derivatives" in n and "sqrt" in n for n in res.meta["notes"])
    # 0/0 poisons every tangent through that node, not only the clamped parameter's
    assert res.tables["energy_per_km_kwh"]["value"].isna().all()
    assert res.tables["peak_power_kw"].set_index("factor").at["vehicle.mass_kg", "value"] == pytest.approx(1.0)
