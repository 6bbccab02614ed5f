"""``ebus-mc simulate``: one bus on one cycle with the full dynamic model."""

from __future__ import annotations

# Lazy imports: start-up time: `ebus-mc --help` imports every command module (see _common)

import json
from pathlib import Path
from typing import List, Optional

import typer

from ._common import (CELL_OPT, DT_OPT, ELEVATION_OPT, INTEGRATOR_OPT, MISSION_HELP, PARAMS_OPT, RESAMPLE_OPT,
                      SET_OPT, SMOOTH_OPT, VEHICLE_OPT, fail, load_cycle_arg, load_mission_arg, load_params_arg,
                      sim_config, table_console)

#: Keys ``simulate --json`` promises (it prints every scalar output, these among them).
SIMULATE_KEYS = ["energy_per_km_kwh", "distance_km", "duration_s", "battery_energy_out_kwh", "regen_energy_kwh",
                 "aux_energy_kwh", "peak_power_kw", "min_soc", "final_soc", "speed_rmse_kmh",
                 "energy_balance_residual"]


def simulate(
    cycle: Optional[str] = typer.Option(None, "--cycle", help="built-in cycle name or a CSV/Parquet file "
                                                               "(default reference)"),
    vehicle: Optional[str] = VEHICLE_OPT,
    mission: Optional[Path] = typer.Option(None, "--mission", help=MISSION_HELP + " (instead of --cycle)"),
    resample_s: Optional[float] = RESAMPLE_OPT,
    speed_smoothing_s: float = SMOOTH_OPT,
    elevation_window_m: float = ELEVATION_OPT,
    elevation_cell_m: float = CELL_OPT,
    params: Optional[Path] = PARAMS_OPT,
    set_: Optional[List[str]] = SET_OPT,
    dt: float = DT_OPT,
    integrator: str = INTEGRATOR_OPT,
    trace_out: Optional[Path] = typer.Option(None, "--trace-out", help="write traces to this Parquet file"),
    trace_dt: float = typer.Option(1.0, "--trace-dt", help="trace interval (s), a multiple of --dt"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Simulate one bus on one cycle with the full dynamic model."""
    if mission is not None and cycle is not None:
        fail("give --cycle or --mission, not both")
    if mission is not None:
        cyc = load_mission_arg(mission, None, resample_s=resample_s, speed_smoothing_s=speed_smoothing_s,
                           elevation_window_m=elevation_window_m, elevation_cell_m=elevation_cell_m)
    else:
        cyc = load_cycle_arg(cycle or "reference")
    p = load_params_arg(params, set_, vehicle)
    cfg = sim_config(dt, integrator, trace_dt)
    from .. import model  # after the inputs are checked: JAX's import takes seconds
    from ..runs import engine

    scalars, traces = model.run(cyc, p, cfg, trace=trace_out is not None)
    if trace_out is not None:
        trace_out.parent.mkdir(parents=True, exist_ok=True)
        traces.to_parquet(trace_out, index=False)
    if as_json:
        out = {k: scalars[k] for k in model.SCALAR_OUTPUTS}
        out["cycle"] = cyc.name
        out["cycle_synthesized"] = bool(cyc.synthesized)
        out["status"] = engine.run_status(scalars, p)
        typer.echo(json.dumps(out))
        return
    _print_run(cyc, scalars, cfg, engine.run_status(scalars, p))
    if trace_out is not None:
        typer.echo(f"traces: {trace_out}")


def _print_run(cyc, s: dict, cfg, status: str) -> None:
    from rich.table import Table

    label = f"{cyc.name}" + (" (SYNTHESIZED cycle)" if cyc.synthesized else "")
    t = Table(title=f"ebus-mc simulate: {label}, {cfg.integrator} dt={cfg.dt:g} s")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    rows = [("energy per km (terminal)", f"{s['energy_per_km_kwh']:.4f} kWh/km"),
            ("energy per km from the cells / pack energy used", f"{s['cell_energy_per_km_kwh']:.4f} kWh/km / "
                                                                f"{s['pack_energy_used_kwh']:.2f} kWh"),
            ("distance / duration", f"{s['distance_km']:.2f} km / {s['duration_s']:.0f} s"),
            ("battery energy out / regenerated in", f"{s['battery_energy_out_kwh']:.2f} / {s['regen_energy_kwh']:.2f} kWh"),
            ("auxiliary energy", f"{s['aux_energy_kwh']:.2f} kWh"),
            ("peak propulsion / regen DC-link power", f"{s['peak_power_kw']:.1f} / {s['peak_regen_power_kw']:.1f} kW"),
            ("SOC min / final", f"{s['min_soc']:.3f} / {s['final_soc']:.3f}"),
            ("min terminal voltage", f"{s['min_voltage_v']:.1f} V"),
            ("speed-tracking RMSE", f"{s['speed_rmse_kmh']:.3f} km/h"),
            ("energy-balance residual", f"{s['energy_balance_residual']:.2e}"),
            ("status", status)]
    for r in rows:
        t.add_row(*r)
    losses = Table(title="where the energy went (kWh)")
    for c in ("rolling", "aero", "grade", "motor copper", "inverter", "gear", "battery", "brakes", "aux"):
        losses.add_column(c, justify="right")
    losses.add_row(*[f"{s[k]:.3f}" for k in ("loss_rolling_kwh", "loss_aero_kwh", "grade_energy_kwh",
                                             "loss_copper_kwh", "loss_inverter_kwh", "loss_gear_kwh",
                                             "loss_battery_kwh", "loss_brake_kwh", "aux_energy_kwh")])
    c = table_console()
    c.print(t)
    c.print(losses)
