"""``ebus-mc bench``: speed against real time and against the FASTSim peer (benchmarks/README.md)."""

from __future__ import annotations

# Lazy imports: start-up time: `ebus-mc --help` imports every command module (see _common)

from pathlib import Path
from typing import Optional

import typer

from ._common import user_errors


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
    from ..bench import BenchError, main as bench_main

    with user_errors(BenchError):
        bench_main(quick=quick, as_json=as_json, out_dir=out, peers=peers, big=big, sweep=not no_sweep,
                   configs=configs, n_values=n, cycle_seconds=cycle_s)
