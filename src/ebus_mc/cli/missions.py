"""``ebus-mc missions``: measured missions (a real bus's logged trips) read into ebus-mc's mission file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._common import ELEVATION_HELP, RESAMPLE_HELP, SMOOTH_HELP, fail, load_mission_arg

app = typer.Typer(help="Measured missions: import a logged trip (ZTBus, ...) as a mission file.",
                  no_args_is_help=True)


@app.command("import")
def import_(
    file: Path = typer.Argument(..., help="the measured mission file (e.g. one ZTBus mission CSV)"),
    fmt: str = typer.Option("ztbus", "--format", help="input format: ztbus (or ebus-mc, a mission Parquet file)"),
    out: Path = typer.Option(..., "--out", help="mission Parquet file to write"),
    resample_s: Optional[float] = typer.Option(None, "--resample-s", help=RESAMPLE_HELP),
    speed_smoothing_s: float = typer.Option(0.0, "--speed-smoothing-s", help=SMOOTH_HELP),
    elevation_window_m: float = typer.Option(200.0, "--elevation-window-m", help=ELEVATION_HELP),
    as_json: bool = typer.Option(False, "--json", help="print the mission's measured figures as JSON"),
):
    """Read a measured mission, check it, derive the model inputs and write them as one Parquet file."""
    from ..cycles.missions import FORMATS, mission_summary, save_mission

    if fmt not in FORMATS:
        fail(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    mission = load_mission_arg(file, fmt, resample_s, speed_smoothing_s, elevation_window_m)
    save_mission(mission, out)
    figures = mission_summary(mission)
    if as_json:
        typer.echo(json.dumps({**figures, "out": str(out)}))
        return
    typer.echo(f"{mission.name}: {figures['distance_km']:.2f} km, {figures['duration_s']:.0f} s"
               + (f", measured {figures['measured_kwh_per_km']:.3f} kWh/km" if "measured_kwh_per_km" in figures
                  else ""))
    if mission.meta.get("citation"):
        typer.echo(f"data: {mission.meta['citation']}")
    typer.echo(f"mission: {out}")
