"""``ebus-mc missions``: measured missions (a real bus's logged trips) read into ebus-mc's mission file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from ._common import CELL_OPT, ELEVATION_OPT, RESAMPLE_OPT, SMOOTH_OPT, fail, load_mission_arg

app = typer.Typer(help="Measured missions: import a logged trip (ZTBus, ...) as a mission file; compare a sweep "
                       "with a measured fleet.",
                  no_args_is_help=True)


@app.command("import")
def import_(
    file: Path = typer.Argument(..., help="the measured mission file (e.g. one ZTBus mission CSV)"),
    fmt: str = typer.Option("ztbus", "--format", help="input format: ztbus (or ebus-mc, a mission Parquet file)"),
    out: Path = typer.Option(..., "--out", help="mission Parquet file to write"),
    resample_s: Optional[float] = RESAMPLE_OPT,
    speed_smoothing_s: float = SMOOTH_OPT,
    elevation_window_m: float = ELEVATION_OPT,
    elevation_cell_m: float = CELL_OPT,
    as_json: bool = typer.Option(False, "--json", help="print the mission's measured figures as JSON"),
):
    """Read a measured mission, check it, derive the model inputs and write them as one Parquet file."""
    from ..cycles.missions import FORMATS, mission_summary, save_mission

    if fmt not in FORMATS:
        fail(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    mission = load_mission_arg(file, fmt, resample_s=resample_s, speed_smoothing_s=speed_smoothing_s,
                           elevation_window_m=elevation_window_m, elevation_cell_m=elevation_cell_m)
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


@app.command("compare")
def compare(
    sweep_dir: Path = typer.Argument(..., help="sweep folder (samples.parquet, manifest.json)"),
    measured: Path = typer.Option(..., "--measured", help="measured missions: a ZTBus metaData CSV "
                                                          "(energyConsumption, drivenDistance, temperature_ambient_mean)"),
    temperature_column: Optional[str] = typer.Option(
        None, "--temperature-column", help="samples column holding each sample's ambient temperature (C) "
                                           "[default: the spec's factor on environment.ambient_temperature_c]"),
    out: Optional[Path] = typer.Option(None, "--out", help="write the comparison as JSON to this file"),
    as_json: bool = typer.Option(False, "--json", help="print the comparison as one JSON object"),
):
    """A sweep's energy per km against a measured fleet: p5 / p50 / p95 and the median per ambient temperature
    band, with their differences and checks (p50 within 10 %, p5 and p95 within 15 %, band medians within 10 %)."""
    from ..fleet import FleetError, compare_sweep_folder, comparison_tables, write_comparison
    from ._common import table_console, user_errors

    with user_errors(FleetError):
        result = compare_sweep_folder(sweep_dir, measured, temperature_column)
    if out is not None:
        write_comparison(result, out)
    if as_json:
        typer.echo(json.dumps(result))
        return
    from rich.table import Table

    c = table_console()
    for frame, title in zip(comparison_tables(result), ("energy per km (kWh/km)", "median per temperature band")):
        t = Table(title=f"{title}: {sweep_dir.name} against {measured.name}")
        for col in frame.columns:
            t.add_column(str(col), justify="right")
        for row in frame.itertuples(index=False):
            t.add_row(*[v if isinstance(v, str) else ("-" if v is None or v != v else f"{v:.4g}") for v in row])
        c.print(t)
    s = result["simulated"]
    c.print(f"{s['flagged']} of {s['samples']} samples flagged (counted, not in the statistics); "
            f"all checks met: {'yes' if result['all_checks_met'] else 'no'}")
    c.print(f"data: {result['citation']}")
    if out is not None:
        typer.echo(f"comparison: {out}")
