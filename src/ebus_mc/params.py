"""Bus parameters: frozen PyTrees in SI units, loaded from TOML.

The nominal set (``data/nominal.toml``) is the reference paper's Table 3 plus
documented assumptions; every entry carries value, unit and source. A
``BusParams`` is a tree of frozen dataclasses whose leaves are JAX arrays, so
``vmap`` can batch any of them (``noise.apply`` gives a leading sample axis to
the ones a noise spec varies).

Names are ``section.field`` paths, e.g. ``motor.stator_resistance_ohm``.
"""

from __future__ import annotations

import dataclasses
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np


class ParameterError(ValueError):
    """A parameter file, override or value is invalid (message names file, field, value)."""


def _pytree(cls):
    """Frozen dataclass registered as a PyTree with every field a data leaf."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


@_pytree
class Vehicle:
    mass_kg: Any
    frontal_area_m2: Any
    drag_coefficient: Any
    rolling_resistance: Any
    gear_ratio: Any
    gear_efficiency: Any
    tyre_radius_m: Any
    inertia_kgm2: Any
    gravity_mps2: Any


@_pytree
class Environment:
    ambient_temperature_c: Any
    air_pressure_pa: Any
    air_gas_constant: Any
    headwind_mps: Any


@_pytree
class Battery:
    cell_nominal_voltage_v: Any
    cell_capacity_ah: Any
    cells_series: Any
    cells_parallel: Any
    initial_soc: Any
    cell_resistance_ohm: Any
    transient_resistance_fraction: Any
    cell_capacitance_f: Any
    temperature_c: Any
    resistance_reference_temperature_c: Any
    resistance_temperature_coefficient: Any
    age_cycles: Any
    nominal_cycles: Any
    ocv_coefficients: Any
    max_charge_current_a: Any
    derate_cell_voltage_v: Any
    min_cell_voltage_v: Any


@_pytree
class Motor:
    pole_pairs: Any
    magnet_flux_vs: Any
    inductance_h: Any
    stator_resistance_ohm: Any
    max_torque_nm: Any
    max_power_w: Any
    max_current_a: Any
    voltage_utilisation: Any
    field_weakening_margin: Any


@_pytree
class Inverter:
    torque_grid_nm: Any
    speed_grid_rad_s: Any
    efficiency: Any


@_pytree
class Control:
    speed_bandwidth_rad_s: Any
    speed_integral_rad_s: Any
    force_time_constant_s: Any
    force_rate_limit_n_per_s: Any
    current_bandwidth_rad_s: Any
    standstill_speed_mps: Any


@_pytree
class Braking:
    regen_max_soc: Any
    regen_min_speed_mps: Any
    regen_max_decel_mps2: Any


@_pytree
class Auxiliary:
    constant_power_w: Any
    scale: Any
    hvac_reference_temperature_c: Any
    heating_w_per_k: Any
    cooling_w_per_k: Any
    comfort_heating_c: Any
    comfort_cooling_c: Any
    min_power_w: Any


@_pytree
class BusParams:
    vehicle: Vehicle
    environment: Environment
    battery: Battery
    motor: Motor
    inverter: Inverter
    control: Control
    braking: Braking
    auxiliary: Auxiliary


SECTIONS: dict[str, type] = {
    "vehicle": Vehicle,
    "environment": Environment,
    "battery": Battery,
    "motor": Motor,
    "inverter": Inverter,
    "control": Control,
    "braking": Braking,
    "auxiliary": Auxiliary,
}

#: Parameters whose value is an array (not a scalar) and its expected ndim.
ARRAY_FIELDS = {
    "battery.ocv_coefficients": 1,
    "inverter.torque_grid_nm": 1,
    "inverter.speed_grid_rad_s": 1,
    "inverter.efficiency": 2,
}

#: Values that must be strictly positive (physics or a division needs it).
POSITIVE_FIELDS = {
    "vehicle.mass_kg", "vehicle.frontal_area_m2", "vehicle.gear_ratio", "vehicle.gear_efficiency",
    "vehicle.tyre_radius_m", "vehicle.gravity_mps2", "environment.air_pressure_pa",
    "environment.air_gas_constant", "battery.cell_capacity_ah", "battery.cells_series",
    "battery.cells_parallel", "battery.cell_resistance_ohm", "battery.cell_capacitance_f",
    "battery.nominal_cycles", "battery.max_charge_current_a", "battery.derate_cell_voltage_v", "motor.pole_pairs",
    "motor.magnet_flux_vs", "motor.inductance_h", "motor.stator_resistance_ohm",
    "motor.max_torque_nm", "motor.max_power_w", "motor.max_current_a", "motor.voltage_utilisation",
    "motor.field_weakening_margin", "control.speed_bandwidth_rad_s", "control.force_time_constant_s",
    "control.force_rate_limit_n_per_s", "control.current_bandwidth_rad_s", "auxiliary.scale",
}
#: Integer-valued counts: a noise factor must keep them whole, the gradient skips them.
COUNT_FIELDS = frozenset({"battery.cells_series", "battery.cells_parallel", "motor.pole_pairs"})
#: Values that must lie in [lo, hi].
RANGES = {
    "vehicle.gear_efficiency": (0.0, 1.0),
    "vehicle.rolling_resistance": (0.0, 0.1),
    "vehicle.drag_coefficient": (0.0, 3.0),
    "battery.initial_soc": (0.0, 1.0),
    "battery.transient_resistance_fraction": (0.0, 1.0),
    "battery.age_cycles": (0.0, 1e6),
    "environment.ambient_temperature_c": (-60.0, 60.0),
    "battery.temperature_c": (-60.0, 80.0),
    "braking.regen_max_soc": (0.0, 1.0),
    "motor.field_weakening_margin": (0.0, 1.0),
    "auxiliary.min_power_w": (0.0, 1e6),
    "auxiliary.constant_power_w": (0.0, 1e6),
}


def float_dtype():
    """float64 when JAX runs with x64 enabled (tests of convergence order), else float32."""
    return jnp.float64 if jax.config.jax_enable_x64 else jnp.float32


def field_paths() -> list[str]:
    """Every parameter as a ``section.field`` path."""
    return [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls)]


def _nominal_toml() -> dict:
    text = resources.files("ebus_mc").joinpath("data/nominal.toml").read_text()
    return tomllib.loads(text)


def parameter_table() -> list[dict]:
    """Rows of (name, value, unit, source) of the nominal set, for docs and reports."""
    raw = _nominal_toml()
    rows = []
    for section, entries in raw.items():
        for name, entry in entries.items():
            rows.append({"name": f"{section}.{name}", "value": entry["value"], "unit": entry["unit"],
                         "source": entry["source"]})
    return rows


def _check_value(path: str, value: Any, origin: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{origin}: parameter '{path}' = {value!r} is not a number") from None
    ndim = ARRAY_FIELDS.get(path, 0)
    if arr.ndim != ndim:
        raise ParameterError(f"{origin}: parameter '{path}' must have {ndim} dimension(s), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{origin}: parameter '{path}' = {value!r} is not finite")
    if path in POSITIVE_FIELDS and np.any(arr <= 0):
        raise ParameterError(f"{origin}: parameter '{path}' = {value!r} must be > 0")
    if path in RANGES:
        lo, hi = RANGES[path]
        if np.any(arr < lo) or np.any(arr > hi):
            raise ParameterError(f"{origin}: parameter '{path}' = {value!r} is outside [{lo}, {hi}]")
    return arr


def _flatten(raw: Mapping, origin: str) -> dict[str, Any]:
    known = set(field_paths())
    out = {}
    for section, entries in raw.items():
        if section not in SECTIONS:
            raise ParameterError(f"{origin}: unknown section [{section}]; expected one of {sorted(SECTIONS)}")
        if not isinstance(entries, Mapping):
            raise ParameterError(f"{origin}: [{section}] must be a table")
        for name, entry in entries.items():
            path = f"{section}.{name}"
            if path not in known:
                raise ParameterError(f"{origin}: unknown parameter '{path}'")
            value = entry["value"] if isinstance(entry, Mapping) else entry
            out[path] = value
    return out


def _build(values: Mapping[str, Any], origin: str) -> BusParams:
    sections = {}
    for section, cls in SECTIONS.items():
        kwargs = {}
        for f in dataclasses.fields(cls):
            path = f"{section}.{f.name}"
            if path not in values:
                raise ParameterError(f"{origin}: parameter '{path}' is missing")
            kwargs[f.name] = jnp.asarray(_check_value(path, values[path], origin), dtype=float_dtype())
        sections[section] = cls(**kwargs)
    params = BusParams(**sections)
    _check_consistency(params, origin)
    return params


def _check_consistency(p: BusParams, origin: str) -> None:
    tg, sg, eff = (np.asarray(p.inverter.torque_grid_nm), np.asarray(p.inverter.speed_grid_rad_s),
                   np.asarray(p.inverter.efficiency))
    if eff.shape != (tg.size, sg.size):
        raise ParameterError(f"{origin}: 'inverter.efficiency' has shape {eff.shape}, expected "
                             f"({tg.size}, {sg.size}) = (torque_grid_nm, speed_grid_rad_s)")
    for name, g in (("torque_grid_nm", tg), ("speed_grid_rad_s", sg)):
        if g.size < 2 or np.any(np.diff(g) <= 0):
            raise ParameterError(f"{origin}: 'inverter.{name}' must be strictly increasing with >= 2 points")
    if np.any(eff <= 0) or np.any(eff > 1):
        raise ParameterError(f"{origin}: 'inverter.efficiency' values must lie in (0, 1]")


def parse_value(text: str) -> Any:
    """Parse the right side of ``--set name=value`` (a TOML value; bare numbers)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raise ParameterError(f"--set: cannot parse value {text!r} (expected a number or a TOML array)") from None


def load_params(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> BusParams:
    """Nominal parameters, updated by a TOML file and then by ``overrides``.

    ``path`` may hold a full set or only the entries to change; ``overrides``
    maps ``section.field`` to a value (as ``--set`` does).
    """
    values = _flatten(_nominal_toml(), "nominal.toml")
    origin = "nominal.toml"
    if path is not None:
        path = Path(path)
        origin = str(path)
        try:
            raw = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ParameterError(f"{path}: parameter file not found") from None
        except tomllib.TOMLDecodeError as e:
            raise ParameterError(f"{path}: not valid TOML: {e}") from None
        values.update(_flatten(raw, str(path)))
    if overrides:
        known = set(field_paths())
        for name, value in overrides.items():
            if name not in known:
                close = [k for k in known if k.endswith("." + name.split(".")[-1])]
                hint = f" (did you mean {close[0]}?)" if close else ""
                raise ParameterError(f"--set: unknown parameter '{name}'{hint}")
            values[name] = parse_value(value) if isinstance(value, str) else value
        origin = f"{origin} + --set"
    return _build(values, origin)


def get_path(params: BusParams, path: str):
    section, name = path.split(".", 1)
    return getattr(getattr(params, section), name)


def replace_path(params: BusParams, path: str, value) -> BusParams:
    """A copy of ``params`` with one leaf replaced (value may carry a batch axis)."""
    if path not in set(field_paths()):
        raise ParameterError(f"unknown parameter '{path}'")
    section, name = path.split(".", 1)
    sec = dataclasses.replace(getattr(params, section), **{name: jnp.asarray(value, dtype=float_dtype())})
    return dataclasses.replace(params, **{section: sec})


def to_flat_dict(params: BusParams) -> dict[str, Any]:
    """``section.field`` -> Python value (lists for arrays), for manifests."""
    out = {}
    for path in field_paths():
        arr = np.asarray(get_path(params, path))
        out[path] = arr.tolist() if arr.ndim else float(arr)
    return out


__all__ = ["BusParams", "ParameterError", "load_params", "get_path", "replace_path", "field_paths",
           "parameter_table", "to_flat_dict"]
