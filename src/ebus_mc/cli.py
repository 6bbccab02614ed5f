"""The `ebus-mc` command line: parses arguments and calls library functions."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List, Optional

import typer

from . import DEFAULT_DT
from .commands import cycles as _cycles_cmd
from .commands import report as _report_cmd
from .commands import sensitivity as _sens_cmd

app = typer.Typer(help="ebus-mc: electric city bus energy demand under uncertainty.", no_args_is_help=True,
                  pretty_exceptions_enable=False, add_completion=False)
app.add_typer(_cycles_cmd.app, name="cycles")
app.command("sensitivity")(_sens_cmd.sensitivity)
app.command("report")(_report_cmd.report)

SIMULATE_KEYS = ["energy_per_km_kwh", "distance_km", "duration_s", "battery_energy_out_kwh", "regen_energy_kwh",
                 "aux_energy_kwh", "peak_power_kw", "min_soc", "final_soc", "speed_rmse_kmh",
                 "energy_balance_residual"]


def fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


def _parse_sets(sets: Optional[List[str]]) -> dict:
    out = {}
    for item in sets or []:
        if "=" not in item:
            fail(f"--set {item!r}: expected NAME=VALUE, e.g. --set vehicle.mass_kg=14000")
        name, value = item.split("=", 1)
        out[name.strip()] = value.strip()
    return out


def load_inputs(cycle: str, params_path: Optional[Path], sets: Optional[List[str]]):
    """(Cycle, BusParams) from CLI arguments, with clean errors."""
    from .cycles.core import CycleError
    from .cycles.io import load_cycle
    from .params import ParameterError, load_params

    try:
        cyc = load_cycle(cycle)
    except (CycleError, FileNotFoundError) as e:
        fail(str(e))
    try:
        params = load_params(params_path, _parse_sets(sets))
    except ParameterError as e:
        fail(str(e))
    return cyc, params


def _config(dt: float, integrator: str, trace_dt: float = 1.0):
    from .model import SimConfig

    try:
        return SimConfig(dt=dt, integrator=integrator, trace_dt=trace_dt)
    except ValueError as e:
        fail(str(e))


@app.command()
def simulate(
    cycle: str = typer.Option("reference", "--cycle", help="built-in cycle name or a CSV/Parquet file"),
    params: Optional[Path] = typer.Option(None, "--params", help="TOML parameter file (entries to change)"),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="override a parameter: section.name=value"),
    dt: float = typer.Option(DEFAULT_DT, "--dt", help="time step (s)"),
    integrator: str = typer.Option("semi-implicit", "--integrator", help="semi-implicit (default) or rk4"),
    trace_out: Optional[Path] = typer.Option(None, "--trace-out", help="write traces to this Parquet file"),
    trace_dt: float = typer.Option(1.0, "--trace-dt", help="trace interval (s), a multiple of --dt"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Simulate one bus on one cycle with the full dynamic model."""
    from . import model

    cyc, p = load_inputs(cycle, params, set_)
    cfg = _config(dt, integrator, trace_dt)
    scalars, traces = model.run(cyc, p, cfg, trace=trace_out is not None)
    if trace_out is not None:
        trace_out.parent.mkdir(parents=True, exist_ok=True)
        traces.to_parquet(trace_out, index=False)
    if as_json:
        out = {k: scalars[k] for k in model.SCALAR_OUTPUTS}
        out["cycle"] = cyc.name
        out["cycle_synthesized"] = bool(cyc.synthesized)
        typer.echo(json.dumps(out))
        return
    _print_run(cyc, scalars, cfg)
    if trace_out is not None:
        typer.echo(f"traces: {trace_out}")


def _print_run(cyc, s: dict, cfg) -> None:
    from rich.console import Console
    from rich.table import Table

    label = f"{cyc.name}" + (" (SYNTHESIZED cycle)" if cyc.synthesized else "")
    t = Table(title=f"ebus-mc simulate: {label}, {cfg.integrator} dt={cfg.dt:g} s")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    rows = [("energy per km", f"{s['energy_per_km_kwh']:.4f} kWh/km"),
            ("distance / duration", f"{s['distance_km']:.2f} km / {s['duration_s']:.0f} s"),
            ("battery energy out / regenerated in", f"{s['battery_energy_out_kwh']:.2f} / {s['regen_energy_kwh']:.2f} kWh"),
            ("auxiliary energy", f"{s['aux_energy_kwh']:.2f} kWh"),
            ("peak propulsion / regen battery power", f"{s['peak_power_kw']:.1f} / {s['peak_regen_power_kw']:.1f} kW"),
            ("SOC min / final", f"{s['min_soc']:.3f} / {s['final_soc']:.3f}"),
            ("min terminal voltage", f"{s['min_voltage_v']:.1f} V"),
            ("speed-tracking RMSE", f"{s['speed_rmse_kmh']:.3f} km/h"),
            ("energy-balance residual", f"{s['energy_balance_residual']:.2e}")]
    for r in rows:
        t.add_row(*r)
    losses = Table(title="where the energy went (kWh)")
    for c in ("rolling", "aero", "grade", "motor copper", "inverter", "gear", "battery", "brakes", "aux"):
        losses.add_column(c, justify="right")
    losses.add_row(*[f"{s[k]:.3f}" for k in ("loss_rolling_kwh", "loss_aero_kwh", "grade_energy_kwh",
                                             "loss_copper_kwh", "loss_inverter_kwh", "loss_gear_kwh",
                                             "loss_battery_kwh", "loss_brake_kwh", "aux_energy_kwh")])
    c = Console()
    if not c.is_terminal:
        c = Console(width=150)
    c.print(t)
    c.print(losses)


@app.command()
def sweep(
    spec: str = typer.Option("paper-2018", "--spec", help="noise spec name (noise_specs/) or TOML path"),
    cycle: str = typer.Option("reference", "--cycle", help="built-in cycle name or a CSV/Parquet file"),
    n: int = typer.Option(4096, "-n", "--n", help="number of samples"),
    sampler: str = typer.Option("sobol", "--sampler", help="mc, lhs or sobol"),
    seed: int = typer.Option(0, "--seed"),
    out: Optional[Path] = typer.Option(None, "--out", help="output folder (default runs/sweep-<spec>-<cycle>-n<N>-s<seed>)"),
    params: Optional[Path] = typer.Option(None, "--params"),
    set_: Optional[List[str]] = typer.Option(None, "--set"),
    dt: float = typer.Option(DEFAULT_DT, "--dt", help="time step (s)"),
    integrator: str = typer.Option("semi-implicit", "--integrator"),
    chunk_size: Optional[int] = typer.Option(None, "--chunk-size", help="samples per batched call (default: from memory)"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing, different sweep in --out"),
    as_json: bool = typer.Option(False, "--json", help="print summary.json"),
    no_progress: bool = typer.Option(False, "--no-progress"),
):
    """Monte Carlo sweep: sample a noise spec, run every sample in batched calls, write results."""
    from .noise.spec import SpecError, load_spec
    from .sweep import SweepError, sweep as run_sweep

    if sampler not in ("mc", "lhs", "sobol"):
        fail(f"--sampler {sampler!r}: expected mc, lhs or sobol")
    if n < 1:
        fail(f"-n {n}: need at least one sample")
    try:
        sp = load_spec(spec)
    except (SpecError, FileNotFoundError) as e:
        fail(str(e))
    cyc, p = load_inputs(cycle, params, set_)
    cfg = _config(dt, integrator)
    out = out or Path("runs") / f"sweep-{sp.name}-{cyc.name}-n{n}-s{seed}"
    try:
        folder = run_sweep(sp, cyc, n=n, sampler=sampler, seed=seed, out_dir=out, params=p, config=cfg,
                           chunk_size=chunk_size, progress=not (no_progress or as_json), overwrite=overwrite)
    except (SweepError, SpecError) as e:
        fail(str(e))
    if as_json:
        typer.echo((folder / "summary.json").read_text())
    else:
        summary_cmd(folder)
        typer.echo(f"results: {folder}")


@app.command("summary")
def summary_cmd(folder: Path = typer.Argument(..., help="a sweep output folder")):
    """Print a sweep's summary as a table."""
    from rich.console import Console
    from rich.table import Table

    from .results import load_summary

    try:
        s = load_summary(folder)
    except FileNotFoundError as e:
        fail(str(e))
    manifest = json.loads((Path(folder) / "manifest.json").read_text()) if (Path(folder) / "manifest.json").exists() else {}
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
    console = Console()
    if not console.is_terminal:
        console = Console(width=150)  # pipes and files get full column names
    console.print(t)
    if s.get("failed_by_reason"):
        typer.echo("flagged (left out of the statistics): "
                   + ", ".join(f"{k}: {v}" for k, v in s["failed_by_reason"].items()))


@app.command()
def run(
    n: int = typer.Option(4096, "-n", "--n"),
    out: Path = typer.Option(Path("runs/default"), "--out"),
    report_out: Optional[Path] = typer.Option(None, "--report-out"),
):
    """The main job on built-in defaults: the default sweep on the reference cycle, then its report."""
    from .noise.spec import load_spec
    from .sweep import sweep as run_sweep

    from .sweep import SweepError

    cyc, p = load_inputs("reference", None, None)
    spec = load_spec("paper-2018")
    try:
        folder = run_sweep(spec, cyc, n=n, sampler="sobol", seed=0, out_dir=out, params=p)
    except SweepError:
        typer.echo(f"{out} holds an older or different sweep: replacing it")
        folder = run_sweep(spec, cyc, n=n, sampler="sobol", seed=0, out_dir=out, params=p, overwrite=True)
    summary_cmd(folder)
    try:
        from .report import build_report
    except ImportError:
        typer.echo(f"results: {folder}")
        return
    index = build_report(folder, out_dir=report_out)
    typer.echo(f"results: {folder}\nreport: open {index}")


@app.command()
def bench(
    quick: bool = typer.Option(False, "--quick", help="a subset on a shorter cycle (about a minute on 2 cores)"),
    as_json: bool = typer.Option(False, "--json", help="print the results as one JSON object"),
    out: Path = typer.Option(Path("benchmarks/results"), "--out", help="folder for the JSON and the PNG"),
    peers: bool = typer.Option(False, "--peers", help="also run FASTSim on the same cycle (needs the peers extra: fastsim)"),
    big: bool = typer.Option(False, "--big", help="also run a 100,000-sample sweep to measure its memory (long)"),
    n: Optional[str] = typer.Option(None, "--n", help="batch sizes instead of the mode's, e.g. 64,4096"),
    configs: Optional[str] = typer.Option(None, "--configs", help="INTEGRATOR:DT list, e.g. semi-implicit:0.01,rk4:0.001"),
    cycle_s: Optional[float] = typer.Option(None, "--cycle-s", help="crop (or repeat) the reference cycle to this length"),
    no_sweep: bool = typer.Option(False, "--no-sweep", help="skip the end-to-end sweeps"),
):
    """Benchmark speed against real time (compile, one sample, batches, memory, sweeps); see benchmarks/README.md."""
    from .bench import BenchError, main as bench_main

    try:
        bench_main(quick=quick, as_json=as_json, out_dir=out, peers=peers, big=big, sweep=not no_sweep,
                   configs=configs, n_values=n, cycle_seconds=cycle_s)
    except BenchError as e:
        fail(str(e))


if __name__ == "__main__":
    app()
