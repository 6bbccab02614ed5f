"""Length buckets: what padding a cycle to its bucket costs, and what sharing a bucket's executable saves.

    PYTHONPATH=src python benchmarks/buckets_bench.py [-n 4096] [--reps 3] [--json FILE] [--no-rtf]
                                                     [--no-compile] [--no-cairns]

1. Warm real-time factor of ``engine.run_batch`` (a sweep's batched core) on N samples of the ``paper-2018``
   spec, on the 1909 s Orange County cycle and on the reference cycle: the cycle unpadded, in its bucket with the
   padding skipped (what every run does), and in its bucket with the padding stepped through (inactive, what
   the padding cost before the block loop stopped at the cycle's end). Same process, the variants interleaved
   rep by rep (the machine is shared: compare the ratios).
2. Compiling a first sweep on a new cycle whose bucket another cycle compiled before: ``ebus-mc sweep -n N``
   as subprocesses on one fresh compile cache, first on CYC_OCC (1909 s), then on ``worst`` (2002 s) and on
   CYC_NewYorkBus (600 s, another bucket, for contrast); ``run_compile_s`` from each sweep's timings.json.
3. Executables a network needs: the buckets of the Cairns weekday's trip durations (scheduled, and 1.2x late),
   with these buckets and with the 10-minute multiples networks used before; and the buckets of the standard
   cycles in cycles/ and ../shared/cycles/. Needs ../shared (skipped without it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
FEED = SHARED / "data" / "gtfs" / "cairns" / "cairns_gtfs.zip"


def warm_rtf(n: int, reps: int) -> dict:
    from ebus_mc import model
    from ebus_mc.cycles import load_cycle
    from ebus_mc.noise.apply import apply_factors
    from ebus_mc.noise.spec import load_spec
    from ebus_mc.params import load_params
    from ebus_mc.runs import engine
    from ebus_mc.runs.sweep import draw_table

    cfg = model.SimConfig()
    spec = load_spec("paper-2018")
    batch = apply_factors(load_params(), draw_table(spec, n, "sobol", 0), spec)
    out = {}
    for name in ("CYC_OCC", "reference"):
        if not _cycle_arg(name):
            out[name] = f"skipped: needs {SHARED / 'cycles' / name}.csv"
            continue
        cyc = load_cycle(_cycle_arg(name))
        variants = {"unpadded": (model.prepare_inputs(cyc, cfg), True),
                    "bucket, padding skipped": (model.bucket_inputs(cyc, cfg), True),
                    "bucket, padding stepped": (model.bucket_inputs(cyc, cfg), False)}
        first, times, results = {}, {k: [] for k in variants}, {}
        for k, (inp, skip) in variants.items():
            t = time.perf_counter()
            results[k] = engine.run_batch(batch, inp, cfg, skip_padding=skip)
            first[k] = time.perf_counter() - t
        for _ in range(reps):
            for k, (inp, skip) in variants.items():
                t = time.perf_counter()
                engine.run_batch(batch, inp, cfg, skip_padding=skip)
                times[k].append(time.perf_counter() - t)
        base = statistics.median(times["unpadded"])
        same = {k: all(_equal(results[k][q], results["unpadded"][q]) for q in results["unpadded"])
                for k in variants}
        out[name] = {"duration_s": cyc.duration_s, "bucket_s": model.bucket_s(cyc.duration_s), "n": n,
                     "variants": {k: {"blocks": int(variants[k][0].speed_cmd.shape[0]),
                                      "first_call_s": round(first[k], 2),
                                      "warm_s_median": round(statistics.median(times[k]), 3),
                                      "warm_s_all": [round(x, 3) for x in times[k]],
                                      "rtf": round(n * cyc.duration_s / statistics.median(times[k]), 0),
                                      "time_vs_unpadded": round(statistics.median(times[k]) / base, 3),
                                      "outputs_equal_unpadded_bit_for_bit": same[k]}
                                  for k in variants}}
        print(json.dumps({name: out[name]}, indent=1), flush=True)
    return out


def _cycle_arg(name: str) -> str | None:
    """A built-in cycle's name, or the path of a shared one (None when ../shared is absent)."""
    path = SHARED / "cycles" / f"{name}.csv"
    return str(path) if path.is_file() else (name if (ROOT / "cycles" / f"{name}.csv").is_file() else None)


def _equal(a, b) -> bool:
    import numpy as np

    return bool(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True))


def first_sweep_compiles(n: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="ebus-mc-buckets-") as tmp:
        env = {**os.environ, "EBUS_MC_COMPILE_CACHE": str(Path(tmp) / "cache"),
               "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
        rows = []
        for cycle in ("CYC_OCC", "worst", "CYC_NewYorkBus"):
            arg = _cycle_arg(cycle)
            if arg is None:
                rows.append({"cycle": cycle, "skipped": "needs ../shared/cycles"})
                continue
            out = Path(tmp) / cycle
            cmd = [sys.executable, "-m", "ebus_mc.cli", "sweep", "-n", str(n), "--cycle", arg, "--out", str(out),
                   "--no-progress"]
            t = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            wall = time.perf_counter() - t
            timings = json.loads((out / "timings.json").read_text())
            rows.append({"cycle": cycle, "wall_s": round(wall, 2), "run_compile_s": round(timings["run_compile_s"], 3),
                         "traces_compile_s": round(timings.get("traces_compile_s", float("nan")), 3),
                         "run_s": round(timings["run_s"], 2)})
            print(json.dumps(rows[-1]), flush=True)
        return {"n": n, "runs": rows, "order": "one fresh compile cache, the runs in this order"}


def old_bucket(duration_s: float) -> float:
    """The network buckets before (10-minute multiples), for comparison."""
    return max(1, math.ceil(duration_s / 600.0 - 1e-9)) * 600.0


def executables() -> dict:
    from ebus_mc import model
    from ebus_mc.cycles import load_cycle

    cycles = {}
    for path in sorted((ROOT / "cycles").glob("*.csv")) + sorted((SHARED / "cycles").glob("*.csv")):
        if path.name.endswith(".grade.csv"):
            continue
        c = load_cycle(path)
        cycles[path.stem] = {"duration_s": round(c.duration_s, 1), "bucket_s": model.bucket_s(c.duration_s)}
    res = {"standard_cycles": cycles,
           "standard_cycles_executables": len({v["bucket_s"] for v in cycles.values()})}
    if FEED.is_file():
        from ebus_mc.networks import import_feed

        t = time.perf_counter()
        net = import_feed(FEED, date="20140602")
        dur = (net.trips["end_s"] - net.trips["start_s"]).to_numpy(float)
        res["cairns"] = {"import_s": round(time.perf_counter() - t, 1), "trips": int(dur.size),
                         "duration_s_min_max": [float(dur.min()), float(dur.max())]}
        for label, factor in (("scheduled", 1.0), ("late_1.2x", 1.2)):
            new = sorted({model.bucket_s(d * factor) for d in dur})
            old = sorted({old_bucket(d * factor) for d in dur})
            pad_new = sum(model.bucket_s(d * factor) for d in dur) / (factor * dur.sum()) - 1.0
            pad_old = sum(old_bucket(d * factor) for d in dur) / (factor * dur.sum()) - 1.0
            res["cairns"][label] = {"buckets_s": new, "executables": len(new), "padding_share": round(pad_new, 3),
                                    "before_10min_buckets_s": old, "before_executables": len(old),
                                    "before_padding_share": round(pad_old, 3)}
        both = sorted({model.bucket_s(d * f) for d in dur for f in (1.0, 1.2)})
        res["cairns"]["scheduled_or_late_executables"] = len(both)
    else:
        res["cairns"] = f"skipped: needs {FEED}"
    print(json.dumps(res, indent=1), flush=True)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=4096)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--no-rtf", action="store_true")
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--no-cairns", action="store_true")
    a = ap.parse_args(argv)
    import ebus_mc  # noqa: F401  (before JAX: the XLA loop-kernel flags)

    res = {"load_average_start": os.getloadavg()}
    if not a.no_cairns:
        res["executables"] = executables()
    if not a.no_rtf:
        res["warm_rtf"] = warm_rtf(a.n, a.reps)
    if not a.no_compile:
        res["first_sweep_compile"] = first_sweep_compiles(a.n)
    res["load_average_end"] = os.getloadavg()
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
