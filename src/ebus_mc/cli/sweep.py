"""``ebus-mc sweep``, ``summary`` and ``run``: Monte Carlo sweeps and their summary table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from .._xla import DEFAULT_DT
from ._common import (SCHEDULER_HELP, VEHICLE_HELP, WORKERS_HELP, check_sampling, load_inputs, load_spec_arg,
                      note, sim_config, table_console, user_errors)


def sweep(
    spec: str = typer.Option("paper-2018", "--spec", help="noise spec name (noise_specs/) or TOML path"),
    cycle: str = typer.Option("reference", "--cycle", help="built-in cycle name or a CSV/Parquet file"),
    n: int = typer.Option(4096, "-n", "--n", help="number of samples"),
    sampler: str = typer.Option("sobol", "--sampler", help="mc, lhs or sobol"),
    seed: int = typer.Option(0, "--seed"),
    out: Optional[Path] = typer.Option(None, "--out", help="output folder (default runs/sweep-<spec>-<cycle>-n<N>-s<seed>)"),
    vehicle: Optional[str] = typer.Option(None, "--vehicle", help=VEHICLE_HELP),
    params: Optional[Path] = typer.Option(None, "--params"),
    set_: Optional[List[str]] = typer.Option(None, "--set"),
    dt: float = typer.Option(DEFAULT_DT, "--dt", help="time step (s)"),
    integrator: str = typer.Option("semi-implicit", "--integrator"),
    chunk_size: Optional[int] = typer.Option(None, "--chunk-size", help="samples per batched call (default: from memory)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing, different sweep in --out"),
    workers: Optional[int] = typer.Option(None, "--workers", metavar="N", help=WORKERS_HELP),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS", help=SCHEDULER_HELP),
    as_json: bool = typer.Option(False, "--json", help="print summary.json"),
    no_progress: bool = typer.Option(False, "--no-progress"),
):
    """Monte Carlo sweep: sample a noise spec, run every sample in batched calls, write results."""
    check_sampling(sampler, n, "sample")
    sp = load_spec_arg(spec)
    cyc, p = load_inputs(cycle, params, set_, vehicle)
    cfg = sim_config(dt, integrator)
    from ..runs.distributed import DistributedError
    from ..noise.spec import SpecError
    from ..runs.sweep import SweepError, sweep as run_sweep

    out = out or Path("runs") / f"sweep-{sp.name}-{cyc.name}-n{n}-s{seed}"
    with user_errors(SweepError, SpecError, DistributedError):
        folder = run_sweep(sp, cyc, n=n, sampler=sampler, seed=seed, out_dir=out, params=p, config=cfg,
                           chunk_size=chunk_size, progress=not (no_progress or as_json), overwrite=overwrite,
                           workers=workers, scheduler=scheduler, log=note)
    if as_json:
        typer.echo((folder / "summary.json").read_text())
    else:
        summary(folder)
        typer.echo(f"results: {folder}")


def summary(folder: Path = typer.Argument(..., help="a sweep output folder")):
    """Print a sweep's summary as a table."""
    from rich.table import Table

    from ..runs.results import load_summary

    with user_errors(FileNotFoundError):
        s = load_summary(folder)
    manifest_path = Path(folder) / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    cyc = manifest.get("cycle", {})
    title = (f"{folder}: {s['n']} samples, {s['failed']} flagged"
             + (f" | spec {manifest['spec']['name']}, cycle {cyc.get('name')}" if manifest else "")
             + (" (SYNTHESIZED)" if cyc.get("synthesized") else ""))
    t = Table(title=title)
    for c in ("output", "mean [95% CI]", "std", "p1", "p5", "p50", "p95 [95% CI]", "p99"):
        t.add_column(c, justify="right")
    for name, d in s["outputs"].items():
        t.add_row(name, f"{d['mean']:.4g} [{d['mean_ci'][0]:.4g}, {d['mean_ci'][1]:.4g}]", f"{d['std']:.3g}",
                  f"{d['p1']:.4g}", f"{d['p5']:.4g}", f"{d['p50']:.4g}",
                  f"{d['p95']:.4g} [{d['p95_ci'][0]:.4g}, {d['p95_ci'][1]:.4g}]", f"{d['p99']:.4g}")
    table_console().print(t)
    if s.get("failed_by_reason"):
        typer.echo("flagged (left out of the statistics): "
                   + ", ".join(f"{k}: {v}" for k, v in s["failed_by_reason"].items()))


def run(
    n: int = typer.Option(4096, "-n", "--n"),
    out: Path = typer.Option(Path("runs/default"), "--out"),
    report_out: Optional[Path] = typer.Option(None, "--report-out"),
):
    """The main job on built-in defaults: the default sweep on the reference cycle, then its report."""
    cyc, p = load_inputs("reference", None, None)
    spec = load_spec_arg("paper-2018")
    from ..runs.sweep import SweepError, SweepMismatch, sweep as run_sweep

    with user_errors(SweepError):
        try:
            folder = run_sweep(spec, cyc, n=n, sampler="sobol", seed=0, out_dir=out, params=p, log=note)
        except SweepMismatch:
            typer.echo(f"{out} holds an older or different sweep: replacing it")
            folder = run_sweep(spec, cyc, n=n, sampler="sobol", seed=0, out_dir=out, params=p, overwrite=True,
                               log=note)
    summary(folder)
    from ..report import ReportError, build_report

    with user_errors(ReportError):
        index = build_report(folder, out_dir=report_out)
    typer.echo(f"results: {folder}\nreport: open {index}")
