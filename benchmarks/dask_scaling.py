"""The same sweep on local threads and on a Dask LocalCluster: throughput, overhead, per-worker compile cost.

    .venv/bin/python benchmarks/dask_scaling.py [--n 65536] [--workers 2] [--cycle reference] [--cycle-s S]
                                                [--chunk-size K] [--cache DIR|off] [--out FILE.json]

Runs ``ebus_mc.runs.sweep.sweep`` twice on the same machine, one after the other,
into fresh folders (no traces, the default chunk size):

1. local threads (the default: one shard thread per core);
2. ``workers=N``: a ``dask.distributed.LocalCluster`` of N worker processes,
   one thread each (started and closed inside the timed call, as
   ``ebus-mc sweep --workers N`` does).

and reports, for each, the wall time of the whole call, its CPU seconds
(this process and the worker processes: what the run cost, which other jobs
on a shared machine do not inflate as they do the wall time), the time of the
chunk loop (``timings.json`` ``run_s``), samples per second and the
real-time factor; the Dask run's overhead against local; how long each
worker's first chunk took against its later ones (the JIT compile every
worker process pays once); and whether the two ``samples.parquet`` files are
byte-identical. ``--cache DIR`` puts JAX's persistent compilation cache in
DIR for the client and the workers (run twice: the second run's workers load the
compiled program instead of compiling it; ``--cache off`` runs without
any cache, the default is ebus-mc's own cache in the user's cache folder,
docs/scaleout.md). ``uptime``'s load average is
printed before and after: the machine may be shared with other jobs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path


def load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def cpu_s() -> float:
    """CPU seconds (user + system) of this process and of its finished children (the workers, once the
    cluster is closed): the cost of a run, which other jobs on a shared machine do not inflate."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_one(label: str, spec, cycle, n: int, out: Path, **kw) -> dict:
    from ebus_mc.runs.sweep import sweep

    c0, t0 = cpu_s(), time.perf_counter()
    sweep(spec, cycle, n=n, sampler="sobol", seed=0, out_dir=out, traces=False, progress=False,
          log=lambda m: print(f"  {m}", flush=True), **kw)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    timings = json.loads((out / "timings.json").read_text())
    row = {"label": label, "wall_s": wall, "cpu_s": cpu, "run_s": timings["run_s"], "samples": n,
           "samples_per_s": n / wall, "rtf": n * cycle.duration_s / wall, "executor": timings.get("executor")}
    tasks = timings.get("tasks") or []
    if tasks:
        per_worker: dict[int, list[float]] = {}
        for t in tasks:  # in the order they finished; a worker's first chunk holds its compile
            per_worker.setdefault(t["worker_pid"], []).append(t["seconds"])
        compile_s: dict[int, float] = {}
        for t in tasks:
            compile_s[t["worker_pid"]] = compile_s.get(t["worker_pid"], 0.0) + t.get("compile_s", 0.0)
        row["worker_compile_s"] = list(compile_s.values())
        first = [v[0] for v in per_worker.values()]
        later = [s for v in per_worker.values() for s in v[1:]]
        row["tasks_per_worker"] = [len(v) for v in per_worker.values()]
        row["first_chunk_s"] = first
        row["later_chunk_median_s"] = statistics.median(later) if later else None
        if later:
            row["compile_per_worker_s"] = [f - row["later_chunk_median_s"] for f in first]
    if timings.get("run_compile_s") is not None:
        row["client_compile_s"] = timings["run_compile_s"]
    print(f"{label}: {wall:.1f} s wall ({row['run_s']:.1f} s chunk loop), {cpu:.1f} CPU s, "
          f"{row['samples_per_s']:,.0f} samples/s, RTF {row['rtf']:,.0f}", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=65536)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cycle", default="reference")
    ap.add_argument("--cycle-s", type=float, default=None,
                    help="crop (or repeat) the cycle to this many seconds (bench.cycle_of_duration)")
    ap.add_argument("--spec", default="paper-2018")
    ap.add_argument("--cache", default=None, help="compilation cache folder (EBUS_MC_COMPILE_CACHE), or off")
    ap.add_argument("--chunk-size", type=int, default=None, help="samples per chunk (default: the sweep's)")
    ap.add_argument("--skip-local", action="store_true", help="only the Dask run")
    ap.add_argument("--out", default=None, help="write the result rows here (JSON)")
    args = ap.parse_args(argv)

    if args.cache:  # before ebus_mc is imported (it configures JAX then); spawned workers inherit it
        os.environ["EBUS_MC_COMPILE_CACHE"] = args.cache if args.cache == "off" else str(Path(args.cache).resolve())
    import ebus_mc  # noqa: F401  (process set-up before JAX)
    from ebus_mc.runs import engine
    from ebus_mc.cycles.io import load_cycle
    from ebus_mc.noise.spec import load_spec

    spec, cycle = load_spec(args.spec), load_cycle(args.cycle)
    if args.cycle_s:
        from ebus_mc.bench import cycle_of_duration

        cycle = cycle_of_duration(cycle, args.cycle_s)
    before = load()
    print(f"machine: {os.cpu_count()} cores, load average {before} (1, 5, 15 min) before; "
          f"local threads: {engine.n_workers()}; n = {args.n} on {cycle.name} ({cycle.duration_s:.0f} s)",
          flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.skip_local:
            rows.append(run_one("local threads", spec, cycle, args.n, tmp / "local", chunk_size=args.chunk_size))
        rows.append(run_one(f"LocalCluster({args.workers} workers x 1 thread)", spec, cycle, args.n, tmp / "dask",
                            workers=args.workers, chunk_size=args.chunk_size))
        identical = None
        if not args.skip_local:
            identical = (tmp / "local" / "samples.parquet").read_bytes() == (tmp / "dask" / "samples.parquet").read_bytes()
            rows[1]["overhead_pct"] = 100.0 * (rows[1]["wall_s"] / rows[0]["wall_s"] - 1.0)
            rows[1]["cpu_overhead_pct"] = 100.0 * (rows[1]["cpu_s"] / rows[0]["cpu_s"] - 1.0)
            print(f"dask overhead against local threads: {rows[1]['overhead_pct']:+.1f} % (wall), "
                  f"{rows[1]['cpu_overhead_pct']:+.1f} % (CPU seconds); "
                  f"samples.parquet byte-identical: {identical}", flush=True)
    d = rows[-1]
    if d.get("compile_per_worker_s"):
        print("per worker: first chunk " + ", ".join(f"{s:.1f}" for s in d["first_chunk_s"])
              + f" s, later chunks {d['later_chunk_median_s']:.1f} s (median): compile + warm-up about "
              + ", ".join(f"{s:.1f}" for s in d["compile_per_worker_s"]) + " s per worker; JAX compile events: "
              + ", ".join(f"{s:.1f}" for s in d["worker_compile_s"]) + " s per worker", flush=True)
    after = load()
    print(f"load average after: {after}", flush=True)
    result = {"rows": rows, "identical": identical, "load_before": before, "load_after": after, "cores": os.cpu_count(),
              "n": args.n, "cycle": cycle.name, "cache": args.cache}
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
