"""Block sweep speed: N Monte Carlo blocks of a block file, end to end, in a fresh process (docs/sizing.md).

    .venv/bin/python benchmarks/block_bench.py [--block reference-day] [-n 4096] [--out FILE.json]

Runs ``ebus-mc block BLOCK -n N --no-progress`` in a subprocess (so start-up,
compile, the trips, the layovers, the Parquet files and the sizing summary
are all counted) into a temporary folder, and reports the wall time, the
time of the trips and layovers alone (``timings.json``: ``run_s``), the
sizing summary's share, the peak resident memory of the child, the number
of CPU cores and threads. The target is the reference-day block (8 trips
of the reference cycle, 10-minute layovers) for 4096 samples in under 60 s
on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def sweep_baseline(n: int) -> float:
    """Wall seconds of ``ebus-mc sweep -n N`` on the reference cycle (one trip), under the same load."""
    with tempfile.TemporaryDirectory(prefix="ebus-mc-block-bench-") as tmp:
        cmd = [sys.executable, "-m", "ebus_mc.cli", "sweep", "-n", str(n), "--out", str(Path(tmp) / "s"),
               "--no-progress", "--json"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"block bench: {' '.join(cmd)} failed:\n{proc.stderr}")
        return time.perf_counter() - t0


def bench(block: str, n: int, extra: list[str]) -> dict:
    with tempfile.TemporaryDirectory(prefix="ebus-mc-block-bench-") as tmp:
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "ebus_mc.cli", "block", block, "-n", str(n), "--out", str(out),
               "--no-progress", "--json", *extra]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"block bench: {' '.join(cmd)} failed:\n{proc.stderr}")
        peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        timings = json.loads((out / "timings.json").read_text())
        summary = json.loads(proc.stdout)
    return {"block": block, "n": n, "wall_s": wall, "run_s": timings["run_s"], "total_s_in_child": timings["total_s"],
            "trips": timings["trips"], "peak_rss_mib": peak_kib / 1024.0, "cpu_count": os.cpu_count(),
            "threads": os.environ.get("EBUS_MC_THREADS", "default (one per core)"),
            "p_feasible": summary["p_feasible"], "required_usable_kwh": summary["required_usable_kwh"],
            "min_charger_kw": summary["min_charger_kw"], "target_s": 60.0, "met": wall < 60.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--block", default="reference-day")
    ap.add_argument("-n", type=int, default=4096)
    ap.add_argument("--out", type=Path, default=None, help="also write the result as JSON here")
    ap.add_argument("--baseline", action="store_true",
                    help="also time 'ebus-mc sweep -n N' (one reference trip) just before, for the ratio")
    ap.add_argument("extra", nargs="*", help="more ebus-mc block options, after --")
    args = ap.parse_args()
    base = sweep_baseline(args.n) if args.baseline else None
    res = bench(args.block, args.n, args.extra)
    if base is not None:
        res["sweep_one_trip_wall_s"] = base
        res["block_over_sweep"] = res["wall_s"] / base
        print(f"baseline: ebus-mc sweep -n {args.n} (one trip) {base:.1f} s wall; block / sweep = "
              f"{res['block_over_sweep']:.2f}")
    res["load_average_1min"] = os.getloadavg()[0]
    print(f"{res['block']}: {res['n']} blocks x {res['trips']} trips in {res['wall_s']:.1f} s wall "
          f"(trips and layovers {res['run_s']:.1f} s, peak RSS {res['peak_rss_mib']:.0f} MiB, "
          f"{res['cpu_count']} cores): {'meets' if res['met'] else 'misses'} the {res['target_s']:g} s target")
    if args.out:
        args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
