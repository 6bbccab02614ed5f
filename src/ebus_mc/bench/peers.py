"""The FASTSim peer, parent side: the matched bus in FASTSim's terms, and running the child process.

The child (``fastsim_peer.py``) runs as a script in a Python that has fastsim
(this one after ``pip install 'ebus-mc[peers]'``, or ``$EBUS_MC_FASTSIM_PYTHON``);
everything it needs travels in its JSON payload.
"""

from __future__ import annotations

# Lazy imports: the benchmark's parent process never loads JAX; fastsim is an optional dependency

import json
import os
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from ..model.outputs import J_PER_KWH
from . import fastsim_peer
from .proc import run_child
from ..cycles.core import grade_at, position_m

FASTSIM_PYTHON_ENV = "EBUS_MC_FASTSIM_PYTHON"


def fastsim_python() -> tuple[str | None, str]:
    env = os.environ.get(FASTSIM_PYTHON_ENV)
    if env:
        return env, f"${FASTSIM_PYTHON_ENV}"
    import importlib.util

    if importlib.util.find_spec("fastsim") is not None:
        return sys.executable, "this Python"
    return None, ""


def fastsim_inputs(cycle, params, ours: dict | None) -> dict:
    """The reference bus in FASTSim's terms (and how each value was matched)."""
    v, b, env, aux = params.vehicle, params.battery, params.environment, params.auxiliary
    f = lambda x: float(np.asarray(x))
    tyre = f(v.tyre_radius_m)
    inertia_mass = f(v.inertia_kgm2) * (f(v.gear_ratio) / tyre) ** 2  # kg, the model's J (i/r)^2 term
    rho = f(env.air_pressure_pa) / (f(env.air_gas_constant) * (f(env.ambient_temperature_c) + 273.15))
    duration = cycle.duration_s
    if ours and ours.get("aux_energy_kwh") is not None:
        aux_w = ours["aux_energy_kwh"] * J_PER_KWH / duration
        aux_src = "our nominal run's mean auxiliary power (same aux energy)"
    else:
        aux_w = f(aux.constant_power_w)
        aux_src = "auxiliary.constant_power_w"
    # battery: one constant efficiency equal to our nominal run's throughput efficiency
    eta_batt, batt_src = 0.98, "assumption 0.98 (no nominal run available)"
    batt_keys = ("loss_battery_kwh", "battery_energy_out_kwh", "regen_energy_kwh")
    if ours and all(ours.get(k) is not None for k in batt_keys):
        thru = ours["battery_energy_out_kwh"] + ours["regen_energy_kwh"]
        if thru > 0:
            eta_batt = 1.0 - ours["loss_battery_kwh"] / thru
            batt_src = "1 - battery loss / battery throughput of our nominal run"
    # motor + inverter: one constant efficiency equal to our nominal run's, on the throughput through them
    eta_em, em_src = 0.9, "0.9, the model's own motor+inverter figure for the BMS derating"
    if ours and all(ours.get(k) is not None for k in ("loss_copper_kwh", "loss_inverter_kwh", "battery_energy_out_kwh",
                                                      "regen_energy_kwh", "aux_energy_kwh")):
        dc_thru = ours["battery_energy_out_kwh"] + ours["regen_energy_kwh"] - ours["aux_energy_kwh"]
        if dc_thru > 0:
            eta_em = 1.0 - (ours["loss_copper_kwh"] + ours["loss_inverter_kwh"]) / dc_thru
            em_src = "1 - (copper + inverter loss) / electrical throughput of our nominal run"
    pos = position_m(cycle)
    grade = grade_at(cycle, pos)
    energy_j = f(b.cells_series) * f(b.cells_parallel) * f(b.cell_capacity_ah) * 3600.0 * f(b.cell_nominal_voltage_v)
    return {
        "time_s": np.asarray(cycle.time_s, float).tolist(), "speed_mps": np.asarray(cycle.speed_mps, float).tolist(),
        "grade": np.asarray(grade, float).tolist(), "ambient_k": f(env.ambient_temperature_c) + 273.15,
        "mass_kg": f(v.mass_kg), "drag_coefficient": f(v.drag_coefficient), "frontal_area_m2": f(v.frontal_area_m2),
        "rolling_resistance": f(v.rolling_resistance), "tyre_radius_m": tyre, "inertia_mass_kg": inertia_mass,
        "gear_efficiency": f(v.gear_efficiency), "motor_efficiency": eta_em, "battery_efficiency": eta_batt,
        "motor_power_w": f(params.motor.max_power_w), "battery_energy_j": energy_j, "initial_soc": f(b.initial_soc),
        "aux_power_w": aux_w, "air_density": rho,
        "matched": {"mass_kg": "vehicle.mass_kg",
                    "drag_coefficient": "vehicle.drag_coefficient, scaled by our air density / FASTSim's "
                                        "(FASTSim fixes its own rho)",
                    "frontal_area_m2": "vehicle.frontal_area_m2",
                    "rolling_resistance": "vehicle.rolling_resistance", "tyre_radius_m": "vehicle.tyre_radius_m",
                    "wheel_inertia": "vehicle.inertia_kgm2 (i/r)^2 as 4 wheels' inertia",
                    "gear_efficiency": "vehicle.gear_efficiency (transmission)",
                    "motor_efficiency": em_src, "battery_efficiency": batt_src, "aux_power_w": aux_src,
                    "motor_power_w": "motor.max_power_w, raised to 1 MW in FASTSim (see benchmarks/README.md)",
                    "battery_energy_j": "cells_series x cells_parallel x Ah x nominal cell voltage",
                    "grade": "grade by position looked up at the commanded position of each time sample"},
    }


def run_fastsim(cycle, params, ours: dict | None, progress: Callable[[str], None],
                pool_processes: int | None = None) -> dict:
    """FASTSim on ``cycle`` with the matched bus: the one-core loop, and with ``pool_processes`` the same runs
    on a pool of that many processes too."""
    py, where = fastsim_python()
    if py is None:
        return {"status": "not installed",
                "message": ("FASTSim is not installed for this Python: `pip install 'ebus-mc[peers]'` "
                            f"(fastsim>=3), or set {FASTSIM_PYTHON_ENV} to a Python that has it; skipped")}
    pay = fastsim_inputs(cycle, params, ours)
    matched = pay.pop("matched")
    if pool_processes:
        pay["pool_processes"] = int(pool_processes)
    progress(f"FASTSim ({where}: {py}) on {cycle.name}" + (f", one core and a pool of {pool_processes}" if
                                                             pool_processes else "") + " ...")
    res = run_child([py, str(Path(fastsim_peer.__file__).resolve())], json.dumps(pay), 900.0)
    mark = fastsim_peer.MARK
    msg = next((json.loads(line[len(mark):]) for line in res["lines"] if line.startswith(mark)), None)
    if res["rc"] != 0 or msg is None:
        return {"status": "error", "python": py,
                "message": f"FASTSim run failed (rc {res['rc']}): {res['stderr_tail'][-1500:]}"}
    return {"status": "ok", "python": py, "version": msg["fastsim"], "cycle": cycle.name,
            "cycle_s": cycle.duration_s, "runs": msg["runs"], "matched": matched,
            "ours_energy_per_km_kwh": (ours or {}).get("energy_per_km_kwh"),
            "inputs": {k: v for k, v in pay.items() if k not in ("time_s", "speed_mps", "grade")}}



