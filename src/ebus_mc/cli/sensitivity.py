"""``ebus-mc sensitivity``: rank the noise factors of a spec (parses options, calls ebus_mc.sensitivity)."""

from __future__ import annotations

# Lazy imports: start-up time: `ebus-mc --help` imports every command module (see _common)

import json
import sys
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from ._common import (CYCLE_OPT, PARAMS_OPT, SCHEDULER_OPT, SEED_OPT, SPEC_OPT, VEHICLE_OPT, WORKERS_OPT, fail,
                      load_cycle_arg, load_params_arg, load_spec_arg, user_errors)


class Method(str, Enum):
    sobol = "sobol"
    morris = "morris"
    oat = "oat"
    grad = "grad"
    corr = "corr"
    all = "all"


def sensitivity(
    method: Method = typer.Option(Method.all, "--method", "-m",
                                  help="sobol | morris | oat | grad | corr | all (corr only with --sweep)."),
    spec: str = SPEC_OPT,
    cycle: str = CYCLE_OPT,
    n: int = typer.Option(1024, "-n", "--n",
                          help="Sobol' base samples (rounded up to a power of 2; n (d + 2) runs)."),
    trajectories: int = typer.Option(40, "--trajectories", help="Morris trajectories (r (d + 1) runs)."),
    levels: int = typer.Option(4, "--levels", help="Morris grid levels (even)."),
    seed: int = SEED_OPT,
    out: Path = typer.Option(Path("runs/sensitivity"), "--out", help="Output folder."),
    sweep: Optional[Path] = typer.Option(None, "--sweep", help="Sweep folder for --method corr (no new runs)."),
    vehicle: Optional[str] = VEHICLE_OPT,
    params: Optional[Path] = PARAMS_OPT,
    q_low: float = typer.Option(0.05, "--q-low", help="OAT low quantile."),
    q_high: float = typer.Option(0.95, "--q-high", help="OAT high quantile."),
    max_failed_fraction: float = typer.Option(
        0.05, "--max-failed-fraction",
        help="Sobol'/Morris: stop if more than this share of blocks/trajectories holds a failed run."),
    accept: list[str] = typer.Option(
        ["voltage_limit", "tracking", "incomplete"], "--accept",
        help="Status reason to count as a valid run when its outputs are finite (repeatable). Default: "
             "voltage_limit, tracking and incomplete: physical outcomes of the factors (one battery string in "
             "the cold derates power and the bus falls behind the command, short of the cycle's distance), "
             "not numerical failures; nan and "
             "energy_imbalance are never accepted. Pass --accept none to be strict."),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Write a PNG per method and output."),
    json_out: bool = typer.Option(False, "--json", help="Print the rankings as one JSON object (only that)."),
    workers: Optional[int] = WORKERS_OPT,
    scheduler: Optional[str] = SCHEDULER_OPT,
) -> None:
    """Rank the noise factors of a spec: Sobol', Morris, OAT tornado, elasticities, sweep correlations."""
    from rich.console import Console

    from .. import sensitivity as sens

    console = Console(stderr=json_out)  # with --json, stdout holds only the JSON
    if method is Method.all:
        methods = [m for m in sens.METHODS if m != "corr" or sweep is not None]
        if sweep is None:
            console.print("[dim]corr skipped: it reads an existing sweep (--sweep DIR)[/dim]")
    else:
        methods = [method.value]
    if "corr" in methods and sweep is None:
        fail("--method corr needs --sweep DIR (a folder written by `ebus-mc sweep`)")

    needs_model = any(m in methods for m in ("sobol", "morris", "oat", "grad"))
    needs_spec = any(m in methods for m in ("sobol", "morris", "oat"))
    problem = cyc = bus_params = None
    if needs_model:
        cyc = load_cycle_arg(cycle)
        bus_params = load_params_arg(params, None, vehicle)
    if needs_spec:
        problem = load_spec_arg(spec)
    from ..runs.distributed import DistributedError, open_runner

    log = lambda msg: console.print(f"[dim]{msg}[/dim]")  # noqa: E731
    with user_errors(sens.SensitivityError, ValueError, FileNotFoundError, DistributedError), \
            open_runner(workers, scheduler, log=log) as runner:
        results = sens.run_methods(
            methods, problem=problem, cycle=cyc, params=bus_params, sweep=sweep, n=n,
            trajectories=trajectories, levels=levels, seed=seed, q_low=q_low, q_high=q_high,
            max_failed_fraction=max_failed_fraction, accept=tuple(a for a in accept if a != "none"),
            log=log, runner=runner)

    run_meta = {"methods": methods, "spec": spec if needs_spec else None, "cycle": cycle if needs_model else None,
                "params": str(params) if params else "nominal", "sweep": str(sweep) if sweep else None,
                "accept": list(accept), "n": n, "trajectories": trajectories, "levels": levels, "seed": seed, "q": [q_low, q_high],
                "argv": sys.argv[1:]}
    folder = sens.save_results(results, out, plots=plots, problem=problem, extra_meta=run_meta)
    if json_out:
        typer.echo(json.dumps(sens.results_to_dict(results)))
        return
    sens.print_results(results, console)
    if len(results) > 1:
        _, summary = sens.compare_rankings(results, problem=problem)
        console.print(f"top {summary['top_n']} by method (energy_per_km_kwh): {summary['top']}")
        console.print(f"in every top set: {summary['common'] or 'none'}; all top sets equal: {summary['agree']}")
    console.print(f"written to {folder}")
