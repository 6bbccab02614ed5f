"""``ebus-mc block`` and ``ebus-mc size``: Monte Carlo blocks of trips, and sizing the battery and charger."""

from __future__ import annotations

# Lazy imports: start-up time: `ebus-mc --help` imports every command module (see _common)

import json
from pathlib import Path
from typing import List, Optional

import typer

from ._common import (CHUNK_SIZE_OPT, DT_OPT, INTEGRATOR_OPT, NO_PROGRESS_OPT, OVERWRITE_OPT, PARAMS_OPT, SAMPLER_OPT,
                      SCHEDULER_OPT, SEED_OPT, SET_OPT, SPEC_OPT, VEHICLE_OPT, WORKERS_OPT, check_sampling, fail,
                      load_params_arg, load_spec_arg, note, sim_config, table_console, user_errors)


def _fractions(text: str, option: str, count: int | None = None) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        fail(f"{option} {text!r}: expected comma-separated numbers, e.g. 0.95,0.99,0.999")
    if not values or (count is not None and len(values) != count):
        fail(f"{option} {text!r}: expected {count or 'one or more'} comma-separated numbers")
    return values


def block(
    file: str = typer.Argument(..., help="block file (TOML) or a built-in block name (reference-day)"),
    n: int = typer.Option(4096, "-n", "--n", help="number of Monte Carlo blocks"),
    spec: str = SPEC_OPT,
    vehicle: Optional[str] = VEHICLE_OPT,
    params: Optional[Path] = PARAMS_OPT,
    set_: Optional[List[str]] = SET_OPT,
    sampler: str = SAMPLER_OPT,
    seed: int = SEED_OPT,
    out: Optional[Path] = typer.Option(None, "--out", help="output folder (default runs/block-<name>-n<N>-s<seed>)"),
    dt: float = DT_OPT,
    integrator: str = INTEGRATOR_OPT,
    chunk_size: Optional[int] = CHUNK_SIZE_OPT,
    overwrite: bool = OVERWRITE_OPT,
    as_json: bool = typer.Option(False, "--json", help="print summary.json (the sizing at 0.95, 0.99, 0.999)"),
    no_progress: bool = NO_PROGRESS_OPT,
    workers: Optional[int] = WORKERS_OPT,
    scheduler: Optional[str] = SCHEDULER_OPT,
):
    """Run N Monte Carlo blocks (a day's trips with layovers and charging); resumable: rerun to continue."""
    check_sampling(sampler, n, "block")
    from ..cycles.core import CycleError
    from ..sizing.blocks import BlockError, block_cycles, load_block

    with user_errors(BlockError, CycleError):
        blk = load_block(file)
        cycles = block_cycles(blk)
    sp = load_spec_arg(spec)
    p = load_params_arg(params, set_, vehicle)
    cfg = sim_config(dt, integrator)
    from ..noise.spec import SpecError
    from ..sizing import run_blocks
    from ..runs.store import FolderError

    out = out or Path("runs") / f"block-{blk.name}-n{n}-s{seed}"
    from ..runs.distributed import DistributedError

    with user_errors(FolderError, SpecError, BlockError, DistributedError):
        folder = run_blocks(blk, sp, n=n, sampler=sampler, seed=seed, out_dir=out, cycles=cycles, params=p, config=cfg,
                            chunk_size=chunk_size, progress=not (no_progress or as_json), overwrite=overwrite,
                            workers=workers, scheduler=scheduler, log=note)
    if as_json:
        typer.echo((folder / "summary.json").read_text())
    else:
        print_sizing(json.loads((folder / "summary.json").read_text()))
        typer.echo(f"results: {folder}")


def size(
    folder: Path = typer.Argument(..., help="a block sweep folder (ebus-mc block), or a sweep folder (one trip)"),
    reliability: str = typer.Option("0.95,0.99,0.999", "--reliability", help="comma-separated probabilities"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    n_boot: int = typer.Option(400, "--n-boot", help="bootstrap resamples for the 95 % intervals"),
    window: str = typer.Option("0.10,0.90", "--window", help="SOC window low,high (a plain sweep folder only)"),
    reserve: float = typer.Option(0.0, "--reserve", help="SOC kept above the window floor (a plain sweep folder only)"),
):
    """Size from a block sweep: usable battery energy (new, end of life), P(finish), trips, least charger power."""
    rel = _fractions(reliability, "--reliability")
    bad = [r for r in rel if not 0.0 < r < 1.0]
    if bad:
        fail(f"--reliability {reliability!r}: value {bad[0]:g} is not a probability strictly between 0 and 1")
    win = _fractions(window, "--window", 2)
    if not 0.0 <= win[0] < win[1] <= 1.0:
        fail(f"--window {window!r}: expected 0 <= low < high <= 1")
    if n_boot < 0:
        fail(f"--n-boot {n_boot}: expected >= 0")
    from ..folders import wrong_folder_message

    wrong = wrong_folder_message(folder, "block sweep or sweep")  # before the sizing code imports JAX
    if wrong:
        fail(wrong)
    from ..sizing import SizingError, size_folder

    with user_errors(SizingError):
        res = size_folder(folder, reliabilities=rel, n_boot=n_boot, soc_window=tuple(win), reserve=reserve)
    if as_json:
        typer.echo(json.dumps(res, indent=2))
    else:
        print_sizing(res)


def _span(value, ci, fmt: str) -> str:
    if value is None:
        return "unbounded"
    text = format(value, fmt)
    if ci and None not in ci:
        text += f" [{format(ci[0], fmt)}, {format(ci[1], fmt)}]"
    elif ci:
        text += f" [{'-' if ci[0] is None else format(ci[0], fmt)}, unbounded]"
    return text


def print_sizing(res: dict) -> None:
    """The sizing answers as a table (values with their 95 % bootstrap intervals)."""
    from rich.table import Table

    ci = res.get("ci", {})
    p_ci = ci.get("p_feasible") or [None, None]
    title = (f"{res.get('block')}: {res['n']} blocks of {res['trips']} trips, charger {res.get('charger_kw', 0):g} kW, "
             f"P(finish) = {res['p_feasible']:.4f} [{_span(p_ci[0], None, '.4f')}, {_span(p_ci[1], None, '.4f')}], "
             f"{res.get('status_failed', 0)} with a flagged trip (counted as failures)")
    t = Table(title=title)
    for c in ("reliability", "usable kWh, new pack", "usable kWh, end of life", "trips completed", "least charger kW"):
        t.add_column(c, justify="right")
    for key, req in res["required_usable_kwh"].items():
        rci = ci.get("required_usable_kwh", {}).get(key, {})
        t.add_row(key, _span(req["new"], rci.get("new"), ".2f"), _span(req["end_of_life"], rci.get("end_of_life"), ".2f"),
                  _span(res["max_trips"][key], ci.get("max_trips", {}).get(key), "d"),
                  "-" if res["min_charger_kw"][key] is None and not res.get("charger_curve")
                  else _span(res["min_charger_kw"][key], (ci.get("min_charger_kw") or {}).get(key), ".0f"))
    table_console().print(t)
