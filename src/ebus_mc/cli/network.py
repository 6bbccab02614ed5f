"""``ebus-mc network import | sweep``: a GTFS feed into a network folder, and every trip and block of it swept."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ._common import fail, note, user_errors

app = typer.Typer(help="Networks from a GTFS feed: import, sweep every trip and block.", no_args_is_help=True)


@app.command("import")
def import_(
    feed: Path = typer.Argument(..., help="GTFS feed: a .zip or a folder of .txt files"),
    out: Path = typer.Option(..., "--out", help="network folder to write (Parquet tables)"),
    date: Optional[str] = typer.Option(None, "--date", help="service day YYYYMMDD (default: the first weekday)"),
    route_types: Optional[str] = typer.Option(None, "--route-types", help="e.g. 3,11,700-799 (default: all)"),
    elevation: Optional[Path] = typer.Option(None, "--elevation", help="CSV: shape_id, shape_dist_traveled (m), "
                                                                         "elevation_m"),
    dem: Optional[Path] = typer.Option(None, "--dem", help="DEM raster (GeoTIFF, metres) sampled along the shapes"),
    blocks: Optional[Path] = typer.Option(None, "--blocks", help="a planner's blocks.csv (block_id, trip_id in order)"),
    min_layover_s: float = typer.Option(300.0, "--min-layover-s", help="forming blocks: least turnaround (s)"),
    max_deadhead_m: float = typer.Option(0.0, "--max-deadhead-m", help="forming blocks: farthest deadhead "
                                                                        "between termini, straight line (m; 0: none)"),
    deadhead_speed_kmh: float = typer.Option(20.0, "--deadhead-speed-kmh", help="forming blocks: deadhead speed"),
    max_stop_offset_m: float = typer.Option(150.0, "--max-stop-offset-m", help="farthest a stop may be from its shape"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing network folder"),
):
    """Import one service day of a GTFS feed: trips, stop distances along the shapes, elevation, blocks."""
    from ..network import BlockRule, NetworkError, import_feed, write_network

    with user_errors(NetworkError):
        rule = BlockRule(min_layover_s=min_layover_s, max_deadhead_m=max_deadhead_m,
                         deadhead_speed_kmh=deadhead_speed_kmh)
        net = import_feed(feed, date=date, route_types=route_types, elevation_csv=elevation, dem=dem,
                          max_stop_offset_m=max_stop_offset_m, blocks_csv=blocks, block_rule=rule,
                          log=lambda m: note(f"warning: {m}"))
        write_network(net, out, overwrite=overwrite)
    m = net.meta
    typer.echo(f"{out}: {m['n_trips']} trips on {m['n_routes']} routes on {m['date']}, "
               f"{net.blocks['block_id'].nunique()} blocks ({', '.join(f'{v} {k}' for k, v in m['blocks'].items())}), "
               f"distances {m['distances']}, elevation {m['elevation']}")
