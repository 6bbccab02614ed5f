"""Benchmarks: speed of the full dynamic model against real time, beside the paper and the peers.

``run_benchmark`` (the ``ebus-mc bench`` command, and ``benchmarks/run_bench.py``)
measures, on the reference cycle, for each integrator and time step offered:

* compile time apart from run time: the first call of a jitted function
  compiles and runs; the compile part is the wall-clock time covered by
  JAX's own compile events (trace, lowering, XLA backend compile) during that
  call, read with ``jax.monitoring`` (nested or concurrent events count
  once); then the same call is timed a few more times and the median is
  reported (results are pulled to the host, which blocks on
  them; a one-sample call uses ``block_until_ready``);
* the one-sample real-time factor (cycle seconds / wall seconds) of
  ``model.simulate`` on one device;
* the batched aggregate real-time factor (samples x cycle seconds / wall
  seconds) of ``engine.run_batch`` (vmapped, chunked as a sweep chunks, the
  shards of a chunk run concurrently) for N = 1 ... 16384, with parameters
  drawn from the ``paper-2018`` noise spec so the batch is real sweep work;
* peak memory: every configuration runs in its own subprocess whose
  ``ru_maxrss`` is read after each point (points run with N ascending, so a
  point's figure is the peak of that process up to and including it);
* how the cost grows with N and with the cycle length (log-log slopes, where
  the throughput saturates);
* the end-to-end wall time and peak memory of ``ebus-mc sweep -n 10000`` as a
  subprocess (sampling, compile, run, Parquet), and of a 100,000-sample sweep
  with ``--big`` (otherwise an estimate, marked as one, from two sweep sizes);
* the machine (CPU model, cores, memory, load, jax/jaxlib versions) and, per
  row, the device it ran on (CPU or a CUDA GPU when JAX sees one).

A point whose run would take longer than the mode allows is measured on a
crop of the reference cycle instead (its row says so, ``cycle_s`` is the
cropped length; the real-time factor hardly depends on the length, see the
cycle-length scaling) or, when even a short crop would be too slow, skipped
with an estimate that is marked as an estimate.

``--peers`` runs FASTSim 3 (NREL, quasi-static) on the same cycle with the
matched bus (mass, Cd, A, rolling resistance, tyre radius, inertia, gear,
motor and battery efficiencies, auxiliary power), in a subprocess of a
Python that has ``fastsim`` (this one, after ``pip install .[peers]``, or
``$EBUS_MC_FASTSIM_PYTHON``), and reports its time per run and energy per km
next to ours.

Module-level imports are standard library and NumPy only: the FASTSim
subprocess imports this module from a Python without JAX.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import DEFAULT_DT, loop_kernels_active  # importing the package does not import jax
from .paper import real_time_factors  # standard library only

SCHEMA = "ebus-mc-bench/1"
MARK = "@@BENCH "  # prefix of the JSON lines a worker subprocess writes on stdout
FASTSIM_PYTHON_ENV = "EBUS_MC_FASTSIM_PYTHON"
DEFAULT_OUT = Path("benchmarks") / "results"
N_ALL = (1, 64, 256, 1024, 4096, 16384)
MIB = 1024.0 * 1024.0

#: Real-time factors to compare with (drawn as horizontal lines on the plot): data/paper_reference.toml.
REFERENCE_POINTS = real_time_factors()

#: Issue 5's targets on the 2-core CPU, reference cycle.
TARGETS = [
    {"key": "default_n4096_rtf", "what": "default integrator, N = 4096: aggregate RTF", "op": ">=", "target": 1e6},
    {"key": "rk4_1ms_n1024_rtf", "what": "RK4 at 1 ms, N = 1024: aggregate RTF", "op": ">=", "target": 2e4},
    {"key": "one_sample_rtf", "what": "one sample, default integrator: RTF", "op": ">=", "target": 1e4},
    {"key": "one_sample_compile_s", "what": "one sample, default integrator: compile (s)", "op": "<=", "target": 5.0},
    {"key": "sweep_10000_s", "what": "ebus-mc sweep -n 10000 end to end (s)", "op": "<", "target": 30.0},
    {"key": "sweep_100k_gib", "what": "100,000-sample sweep peak memory (GiB)", "op": "<", "target": 4.0},
]


class BenchError(RuntimeError):
    """A benchmark could not be set up (bad option, missing file)."""


# ----------------------------------------------------------------------------------------------
# plans: what each mode measures
# ----------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ConfigPlan:
    """One integrator and time step: which points to measure."""

    integrator: str
    dt: float
    n_values: tuple = N_ALL
    one_sample: bool = True
    expect_nan: bool = False      # a configuration known to diverge: measured to show it is flagged
    default: bool = False         # the project's default configuration
    max_run_s: float | None = None  # overrides the mode's limit for one timed run
    max_run_n: tuple | None = None  # ... only at these batch sizes (None: at all of them)
    scale_factor: float = 1.0     # its points start from this fraction of the mode's cycle

    @property
    def label(self) -> str:
        return config_label(self.integrator, self.dt)


def config_label(integrator: str, dt: float) -> str:
    ms = dt * 1000.0
    return f"{integrator} {ms:g} ms"


@dataclasses.dataclass(frozen=True)
class Mode:
    name: str
    cycle_scale: float            # fraction of the reference cycle every point starts from
    configs: tuple
    repeats: int                  # timed runs after the first call (median reported)
    repeat_budget_s: float        # stop repeating once the timed runs add up to this
    max_run_s: float              # a point whose one run would take longer is cropped or skipped
    scaling_n: int                # N of the cycle-length scaling
    scaling_scales: tuple         # cycle lengths (fractions of the reference) of that scaling
    sweep_n: tuple                # sweep sizes run end to end
    sweep_scale: float            # cycle of those sweeps (fraction of the reference; 1 = `reference`)
    min_scale: float = 1.0 / 64   # shortest crop an expensive point may use
    share_worker: bool = False    # the non-default configurations share one process (saves start-ups)
    worker_timeout_s: float = 1800.0
    sweep_timeout_s: float = 900.0


#: A timed run may take this long before the point is cropped, for the configurations issue 5 sets targets
#: for on the full reference cycle (the default at every N; RK4 at 1 ms at N = 1024 only: ~70 s a run here).
TARGET_MAX_RUN_S = 100.0


def _run_limits(integrator: str, dt: float) -> dict:
    """``max_run_s``/``max_run_n`` of a ConfigPlan: the longer limit where issue 5 sets a target."""
    if integrator == "semi-implicit" and dt == DEFAULT_DT:
        return dict(max_run_s=TARGET_MAX_RUN_S, max_run_n=None)
    if integrator == "rk4" and dt == 0.001:
        return dict(max_run_s=TARGET_MAX_RUN_S, max_run_n=(1024,))
    return {}


def _default_configs_full() -> tuple:
    return (
        ConfigPlan("semi-implicit", DEFAULT_DT, N_ALL, default=True, **_run_limits("semi-implicit", DEFAULT_DT)),
        ConfigPlan("semi-implicit", 0.01, N_ALL),
        ConfigPlan("semi-implicit", 0.001, N_ALL),
        ConfigPlan("rk4", 0.001, N_ALL, **_run_limits("rk4", 0.001)),
        ConfigPlan("rk4", 0.01, (64,), expect_nan=True),
    )


FULL = Mode(name="full", cycle_scale=1.0, configs=_default_configs_full(), repeats=3, repeat_budget_s=30.0,
            max_run_s=40.0, scaling_n=1024, scaling_scales=(0.25, 0.5, 1.0, 2.0), sweep_n=(10000, 20000),
            sweep_scale=1.0)

QUICK = Mode(name="quick", cycle_scale=0.25,
             configs=(ConfigPlan("semi-implicit", DEFAULT_DT, (1, 64, 1024), default=True),
                      ConfigPlan("rk4", 0.001, (), scale_factor=0.125),
                      ConfigPlan("rk4", 0.01, (), expect_nan=True)),
             repeats=2, repeat_budget_s=3.0, max_run_s=4.0, scaling_n=64, scaling_scales=(0.0625, 0.125, 0.25),
             sweep_n=(256,), sweep_scale=0.125, worker_timeout_s=300.0, sweep_timeout_s=300.0, share_worker=True)


def parse_configs(text: str | None) -> tuple | None:
    """``"semi-implicit:0.01,rk4:0.001"`` -> ConfigPlans (None: the mode's own)."""
    if not text:
        return None
    out = []
    for i, item in enumerate(t.strip() for t in text.split(",") if t.strip()):
        if ":" not in item:
            raise BenchError(f"--configs {item!r}: expected INTEGRATOR:DT_S, e.g. semi-implicit:0.01 or rk4:0.001")
        integ, dt_text = item.split(":", 1)
        integ = integ.strip()
        if integ not in ("semi-implicit", "rk4"):
            raise BenchError(f"--configs {item!r}: integrator {integ!r} is not semi-implicit or rk4")
        try:
            dt = float(dt_text)
        except ValueError:
            raise BenchError(f"--configs {item!r}: time step {dt_text!r} is not a number of seconds") from None
        if not (dt > 0 and math.isfinite(dt)):
            raise BenchError(f"--configs {item!r}: time step must be > 0 s")
        default = i == 0 and integ == "semi-implicit" and dt == DEFAULT_DT
        out.append(ConfigPlan(integ, dt, N_ALL, default=default, expect_nan=(integ == "rk4" and dt > 0.003),
                              **_run_limits(integ, dt)))
    return tuple(out)


def parse_n_values(text: str | None) -> tuple | None:
    if not text:
        return None
    try:
        values = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise BenchError(f"--n {text!r}: expected comma-separated whole numbers, e.g. 64,4096") from None
    if not values or min(values) < 1:
        raise BenchError(f"--n {text!r}: batch sizes must be >= 1")
    return tuple(sorted(set(values)))


# ----------------------------------------------------------------------------------------------
# cycles of other lengths
# ----------------------------------------------------------------------------------------------

def cycle_of_duration(cycle, seconds: float):
    """The cycle cropped to ``seconds`` or repeated (end to end, grade continued by position) up to it."""
    duration = cycle.duration_s
    if seconds <= 0:
        raise BenchError(f"cycle length must be > 0 s, got {seconds}")
    if abs(seconds - duration) < 1e-6:
        return cycle
    if seconds > duration:
        cycle = _repeat_cycle(cycle, int(math.ceil(seconds / duration - 1e-9)))
    keep = cycle.time_s <= seconds + 1e-9
    if keep.sum() < 2:
        raise BenchError(f"a {seconds:g} s crop of cycle {cycle.name!r} holds fewer than two samples")
    cut = lambda a: None if a is None else np.asarray(a)[keep]
    meta = dict(cycle.meta)
    meta["bench_length_s"] = float(seconds)
    return dataclasses.replace(cycle, name=f"{cycle.name}[{seconds:g}s]", time_s=cycle.time_s[keep],
                               speed_mps=cycle.speed_mps[keep], aux_power_w=cut(cycle.aux_power_w),
                               stop=cut(cycle.stop), coast=cut(cycle.coast), meta=meta)


def _repeat_cycle(cycle, k: int):
    if k <= 1:
        return cycle
    t = np.asarray(cycle.time_s, float)
    step = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    period = float(t[-1] - t[0]) + step
    route = max(float(np.trapezoid(cycle.speed_mps, t)), 1.0)
    xs, gs = [], []
    for i in range(k):
        x = np.asarray(cycle.grade_distance_m, float)
        g = np.asarray(cycle.grade, float)
        if i < k - 1:
            m = x < route - 1e-6
            x, g = x[m], g[m]
        xs.append(x + i * route)
        gs.append(g)
    tile = lambda a: None if a is None else np.concatenate([np.asarray(a)] * k)
    return dataclasses.replace(cycle, time_s=np.concatenate([t - t[0] + i * period for i in range(k)]),
                               speed_mps=tile(cycle.speed_mps), grade_distance_m=np.concatenate(xs),
                               grade=np.concatenate(gs), aux_power_w=tile(cycle.aux_power_w), stop=tile(cycle.stop),
                               coast=tile(cycle.coast))


def _reference_cycle():
    from .cycles.io import load_cycle

    return load_cycle("reference")


# ----------------------------------------------------------------------------------------------
# the machine
# ----------------------------------------------------------------------------------------------

def machine_info() -> dict:
    """CPU model, cores, memory, load and versions (no JAX import: the workers report their devices)."""
    cpu, flags = None, ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and cpu is None:
                cpu = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and not flags:
                flags = line.split(":", 1)[1]
    except OSError:
        pass
    mem_total = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem_total = int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    versions = {}
    for pkg in ("ebus-mc", "jax", "jaxlib", "jax-cuda12-plugin", "numpy", "fastsim"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return {
        "cpu_model": cpu or platform.processor() or "unknown",
        "cpu_flags": sorted(f for f in ("avx2", "avx512f", "fma") if f" {f} " in f" {flags} "),
        "cores": os.cpu_count(), "cores_usable": usable,
        "memory_gib": None if mem_total is None else round(mem_total / 2**30, 1),
        "platform": platform.platform(), "python": platform.python_version(), "versions": versions,
        "xla_flags": os.environ.get("XLA_FLAGS", ""), "load_average_start": _loadavg(),
    }


def _loop_kernels(machine: dict) -> bool:
    """Whether the workers compiled the time-step loops as one kernel each (ebus_mc/__init__.py)."""
    return loop_kernels_active(machine.get("xla_flags_workers") or machine.get("xla_flags") or "")


def _loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


# ----------------------------------------------------------------------------------------------
# the worker: one subprocess per configuration
# ----------------------------------------------------------------------------------------------

def _emit(obj: dict) -> None:
    sys.stdout.write(MARK + json.dumps(obj, default=_json_default) + "\n")
    sys.stdout.flush()


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _maxrss_mib() -> float:
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return kib / 1024.0 if sys.platform != "darwin" else kib / MIB


def _rss_mib() -> float | None:
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / MIB
    except (OSError, ValueError, IndexError):
        return None


class _Worker:
    """Runs the jobs of one configuration; every job emits one row."""

    PROBE_N = 64

    def __init__(self, payload: dict):
        t0 = time.perf_counter()
        import jax

        # measure compiles, never reuse them from a disk cache
        try:
            jax.config.update("jax_enable_compilation_cache", False)
        except (AttributeError, KeyError, ValueError):
            pass
        from jax import monitoring

        self.jax = jax
        self.compile_events: list[tuple[float, float]] = []  # (start, end) on perf_counter's clock

        def listen(name, secs, **kw):
            if "/compile/" in name or "compilation" in name:
                end = time.perf_counter()
                self.compile_events.append((end - float(secs), end))

        monitoring.register_event_duration_secs_listener(listen)
        from . import engine, model
        from .params import load_params

        self.engine, self.model = engine, model
        self.params = load_params()
        self.reference = _reference_cycle()
        self.payload = payload
        self.cost: dict[tuple, float] = {}   # (kind, config) -> wall seconds per lane-step of the last point
        devs = jax.devices()
        self.device = {"platform": devs[0].platform, "kind": devs[0].device_kind, "count": len(devs),
                       "threads": engine.n_workers()}
        self.import_s = time.perf_counter() - t0
        self.baseline_rss_mib = _rss_mib()
        self._spec = None

    # -- helpers ---------------------------------------------------------------------------------
    def cycle(self, scale: float):
        return cycle_of_duration(self.reference, self.reference.duration_s * scale)

    def spec(self):
        if self._spec is None:
            from .noise.spec import load_spec

            self._spec = load_spec("paper-2018")
        return self._spec

    def batched_params(self, n: int):
        """n parameter sets drawn from the paper-2018 spec (plain Monte Carlo, seed 0)."""
        from .noise.apply import apply_factors
        from .noise.samplers import sample_unit

        spec = self.spec()
        table = spec.ppf(sample_unit(spec.d, n, "mc", 0))
        table.insert(0, "sample", np.arange(n, dtype=np.int64))
        return apply_factors(self.params, table, spec)

    def device_memory(self):
        try:
            stats = self.jax.devices()[0].memory_stats() or {}
        except Exception:  # not offered on every backend
            return None
        peak = stats.get("peak_bytes_in_use")
        return None if peak is None else peak / MIB

    def timed(self, call: Callable[[], Any], repeats: int, budget_s: float):
        """First call (compile + run), then up to ``repeats`` timed calls within ``budget_s``."""
        self.compile_events.clear()
        t0 = time.perf_counter()
        out = call()
        first = time.perf_counter() - t0
        compile_s = _covered_seconds(self.compile_events)
        runs: list[float] = []
        while len(runs) < max(repeats, 1):
            t0 = time.perf_counter()
            out = call()
            runs.append(time.perf_counter() - t0)
            if sum(runs) >= budget_s:
                break
        return out, first, compile_s, runs

    # -- one job ---------------------------------------------------------------------------------
    def run_job(self, job: dict) -> dict:
        model, engine = self.model, self.engine
        cfg = model.SimConfig(dt=job["dt"], integrator=job["integrator"])
        kind = job["kind"]
        n = int(job.get("n") or 1)
        if kind == "one-sample":
            chunk, lanes = 1, 1
        else:
            chunk = engine._round_chunk(engine.default_chunk_size(n))  # what run_batch will use
            lanes = -(-n // chunk) * chunk
        scale = float(job["scale"])
        full_steps = int(self.reference.duration_s * scale / cfg.dt)
        row = {"config": config_label(cfg.integrator, cfg.dt), "integrator": cfg.integrator, "dt_s": cfg.dt,
               "kind": kind, "n": n, "lanes": lanes, "chunk": chunk, "default": bool(job.get("default")),
               "device": dict(self.device), "requested_cycle_s": round(self.reference.duration_s * scale, 3)}
        # crop when the last measured cost says one run would be too long
        key = ("one" if kind == "one-sample" else "batch", row["config"])
        if kind == "batched" and key not in self.cost and n > self.PROBE_N and not job.get("no_crop"):
            # no batched cost yet (a one-sample cost would overestimate a big batch by orders of magnitude):
            # calibrate with a small batch on a short crop, not reported
            self.run_job({**job, "n": self.PROBE_N, "scale": min(scale, 1 / 16), "no_crop": True})
            row["note"] = f"crop decided from a N={self.PROBE_N} probe"
        est = self.cost.get(key, self.cost.get(("one", row["config"])))  # a lane costs no more than one sample
        max_run = float(job["max_run_s"])
        if est is not None and not job.get("no_crop"):
            full_est = est * lanes * full_steps
            s = 1.0
            while full_est * s > max_run and scale * s / 2 >= job.get("min_scale", 1 / 64) - 1e-12:
                s /= 2
            if full_est * s > max_run:
                rtf_est = n * self.reference.duration_s * scale / full_est
                row.update(status="skipped", estimate=True, cycle_s=row["requested_cycle_s"],
                           run_s_estimate=full_est, rtf_estimate=rtf_est,
                           note=(f"skipped: one run estimated at {full_est:.0f} s (> {max_run:g} s even on a "
                                 f"{scale * s * self.reference.duration_s:.0f} s crop); estimate from the "
                                 f"previous point's cost per sample-step, linear in N (pessimistic)"))
                return row
            if s < 1.0:
                scale *= s
                crop = (f"measured on a {self.reference.duration_s * scale:.0f} s crop of the reference cycle "
                        f"(a full-cycle run was estimated at {full_est:.0f} s)")
                row["note"] = crop + (f"; {row['note']}" if row.get("note") else "")
                row["cropped"] = True
        cyc = self.cycle(scale)
        inputs = model.prepare_inputs(cyc, cfg)
        steps = int(math.floor(cyc.duration_s / cfg.dt + 1e-9))
        row.update(cycle_s=round(cyc.duration_s, 3), steps=steps)
        if kind == "one-sample":
            p = self.params

            row["device"].update(count=1, threads=1)  # unbatched: model.simulate, one call on the first device

            def call():
                return self.jax.block_until_ready(model.simulate(p, inputs, cfg))

            out, first, compile_s, runs = self.timed(call, job["repeats"], job["repeat_budget_s"])
            scalars = {k: np.atleast_1d(np.asarray(v)) for k, v in out.scalars.items()}
            status = engine.status_column(scalars, p)
        else:
            pb = self.batched_params(n)

            def call():
                return engine.run_batch(pb, inputs, cfg, chunk_size=chunk)

            scalars, first, compile_s, runs = self.timed(call, job["repeats"], job["repeat_budget_s"])
            status = engine.status_column(scalars, pb.params)
        run_s = float(np.median(runs))
        self.cost[key] = run_s / max(lanes * steps, 1)
        energy = np.asarray(scalars["energy_per_km_kwh"], float)
        finite = np.isfinite(energy)
        nan_samples = int(sum("nan" in s.split(";") for s in status))
        flagged = int(np.sum(status != "ok"))
        row.update(
            compile_s=compile_s, first_call_s=first, run_s=run_s, run_s_all=runs, repeats=len(runs),
            rtf=n * cyc.duration_s / run_s, rtf_best=n * cyc.duration_s / min(runs),
            sample_steps_per_s=n * steps / run_s, load_average=_loadavg(),
            wall_per_sample_ms=1000.0 * run_s / n,
            energy_per_km_kwh=float(np.median(energy[finite])) if finite.any() else None,
            nan_samples=nan_samples, flagged_samples=flagged,
            peak_rss_mib=_maxrss_mib(), rss_mib=_rss_mib(), device_peak_mib=self.device_memory(),
        )
        if kind == "one-sample":
            row["scalars"] = {k: float(scalars[k][0]) for k in (
                "energy_per_km_kwh", "distance_km", "duration_s", "net_battery_energy_kwh", "battery_energy_out_kwh",
                "regen_energy_kwh", "aux_energy_kwh", "loss_battery_kwh", "loss_copper_kwh", "loss_inverter_kwh",
                "loss_gear_kwh", "loss_brake_kwh", "speed_rmse_kmh") if k in scalars}
        if nan_samples:
            row["status"] = "nan"
            expected = " (expected: explicit RK4 is unstable at this step, the stiff current loop)" \
                if job.get("expect_nan") else ""
            row["note"] = (row.get("note", "") + "; " if row.get("note") else "") + (
                f"diverged: {nan_samples} of {n} samples NaN, flagged 'nan' per sample{expected}")
        else:
            row["status"] = "ok"
            if job.get("expect_nan"):
                row["note"] = (row.get("note", "") + "; " if row.get("note") else "") + \
                    "expected NaN (explicit RK4 at a large step) but every sample stayed finite"
        return row


def _device_text(d: dict) -> str:
    """``cpu x1, 2 thr``: the platform, its device count, and how many shards run at once."""
    text = f"{d.get('platform', '')} x{d.get('count', '')}"
    return text + (f", {d['threads']} thr" if d.get("threads") else "")


def _covered_seconds(intervals: list[tuple[float, float]]) -> float:
    """Wall-clock seconds covered by any of the intervals: JAX's trace/lower/compile events nest, and
    executables for several devices may compile in parallel threads, so their durations do not add up."""
    total, end = 0.0, -math.inf
    for a, b in sorted(intervals):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


def _worker_main() -> None:
    payload = json.loads(sys.stdin.read())
    w = _Worker(payload)
    _emit({"event": "ready", "device": w.device, "import_s": w.import_s, "baseline_rss_mib": w.baseline_rss_mib,
           "xla_flags": os.environ.get("XLA_FLAGS", ""), "devices": w.engine.n_devices()})
    for job in payload["jobs"]:
        try:
            row = w.run_job(job)
        except Exception as e:  # a failed point is reported, the others still run
            row = {"config": config_label(job["integrator"], job["dt"]), "integrator": job["integrator"],
                   "dt_s": job["dt"], "kind": job["kind"], "n": job.get("n") or 1, "status": "error",
                   "note": f"{type(e).__name__}: {e}", "device": w.device, "peak_rss_mib": _maxrss_mib()}
        row["group"] = job.get("group", "n")
        row["baseline_rss_mib"] = w.baseline_rss_mib
        _emit({"event": "row", "row": row})
    _emit({"event": "done", "peak_rss_mib": _maxrss_mib()})


# ----------------------------------------------------------------------------------------------
# subprocesses
# ----------------------------------------------------------------------------------------------

def _child_env() -> dict:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def _run_child(argv: list[str], stdin_text: str | None, timeout_s: float, on_line: Callable[[str], None] | None = None,
               cwd: str | None = None) -> dict:
    """Run a child; returns wall seconds, its own rusage peak memory, rc, stdout lines and stderr tail."""
    err = tempfile.TemporaryFile(mode="w+")
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdin=subprocess.PIPE if stdin_text is not None else subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=err, text=True, env=_child_env(), cwd=cwd)
    lines: list[str] = []

    def reader():
        for line in proc.stdout:
            lines.append(line)
            if on_line:
                on_line(line)

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    if stdin_text is not None:
        proc.stdin.write(stdin_text)
        proc.stdin.close()
    timed_out = False
    rusage = None
    deadline = t0 + timeout_s
    while True:
        pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
        if pid == proc.pid:
            rusage, rc = ru, os.waitstatus_to_exitcode(status)
            proc.returncode = rc
            break
        if time.perf_counter() > deadline:
            timed_out = True
            proc.kill()  # our own child, by its pid
            _, status, rusage = os.wait4(proc.pid, 0)
            rc = os.waitstatus_to_exitcode(status)
            proc.returncode = rc
            break
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    th.join(timeout=5)
    err.seek(0)
    stderr = err.read()
    err.close()
    return {"wall_s": wall, "rc": rc, "timed_out": timed_out, "lines": lines, "stderr_tail": stderr[-3000:],
            "peak_rss_mib": (rusage.ru_maxrss / 1024.0) if rusage else None}


def _jobs_for(plan: ConfigPlan, mode: Mode, n_values: tuple | None, scale: float) -> list[dict]:
    base = {"integrator": plan.integrator, "dt": plan.dt, "repeats": mode.repeats,
            "repeat_budget_s": mode.repeat_budget_s, "max_run_s": plan.max_run_s or mode.max_run_s,
            "min_scale": mode.min_scale, "expect_nan": plan.expect_nan, "default": plan.default}
    jobs = []
    if plan.one_sample:
        jobs.append({**base, "kind": "one-sample", "n": 1, "scale": scale, "group": "one"})
    ns = plan.n_values if (n_values is None or plan.expect_nan) else n_values
    for n in sorted(ns):
        limit = base["max_run_s"] if plan.max_run_n is None or n in plan.max_run_n else mode.max_run_s
        jobs.append({**base, "kind": "batched", "n": int(n), "scale": scale, "group": "n", "max_run_s": limit})
    return jobs


def _scaling_jobs(plan: ConfigPlan, mode: Mode, scales: tuple, n: int) -> list[dict]:
    return [{"integrator": plan.integrator, "dt": plan.dt, "repeats": mode.repeats,
             "repeat_budget_s": mode.repeat_budget_s, "max_run_s": 1e9, "no_crop": True, "kind": "batched",
             "n": int(n), "scale": float(s), "group": "length", "default": plan.default, "expect_nan": False}
            for s in sorted(scales)]


def run_worker(jobs: list[dict], timeout_s: float, progress: Callable[[str], None]) -> tuple[list[dict], dict]:
    """Run jobs in one fresh subprocess; returns its rows and what it said about itself."""
    info: dict = {}
    rows: list[dict] = []

    def on_line(line: str):
        if not line.startswith(MARK):
            return
        msg = json.loads(line[len(MARK):])
        if msg["event"] == "ready":
            info.update(msg)
        elif msg["event"] == "row":
            rows.append(msg["row"])
            progress(_row_line(msg["row"]))
        elif msg["event"] == "done":
            info["peak_rss_mib"] = msg["peak_rss_mib"]

    res = _run_child([sys.executable, "-m", "ebus_mc.bench", "_worker"], json.dumps({"jobs": jobs}), timeout_s,
                     on_line=on_line)
    info.update(wall_s=res["wall_s"], rc=res["rc"], timed_out=res["timed_out"],
                process_peak_rss_mib=res["peak_rss_mib"])
    if res["rc"] != 0 or res["timed_out"]:
        why = (f"worker timed out after {timeout_s:.0f} s" if res["timed_out"]
               else f"worker exited with {res['rc']}: {res['stderr_tail'][-600:]}")
        info["error"] = why
        for j in jobs[len(rows):]:
            rows.append({"config": config_label(j["integrator"], j["dt"]), "integrator": j["integrator"],
                         "dt_s": j["dt"], "kind": j["kind"], "n": j["n"], "group": j.get("group"),
                         "status": "error", "note": why})
    return rows, info


def _row_line(r: dict) -> str:
    if r.get("status") in ("ok", "nan"):
        return (f"  {r['config']:<20} {r['kind']:<10} N={r['n']:<6} {r.get('cycle_s', 0):>7.0f} s cycle  "
                f"compile {r['compile_s']:6.2f} s  run {r['run_s']:8.3f} s  RTF {r['rtf']:>12,.0f}  "
                f"peak {r['peak_rss_mib']:,.0f} MiB  {r['status']}")
    return f"  {r['config']:<20} {r['kind']:<10} N={r['n']:<6} {r.get('note') or r.get('status')}"


# ----------------------------------------------------------------------------------------------
# end-to-end sweeps
# ----------------------------------------------------------------------------------------------

def run_sweep_e2e(n: int, scale: float, timeout_s: float, workdir: Path) -> dict:
    """``ebus-mc sweep -n N`` as a subprocess: wall time and peak memory of the whole process."""
    argv = [sys.executable, "-m", "ebus_mc.cli", "sweep", "-n", str(n), "--no-progress", "--overwrite"]
    cycle_name = "reference"
    if abs(scale - 1.0) > 1e-9:
        from .cycles.io import save_cycle

        cyc = cycle_of_duration(_reference_cycle(), _reference_cycle().duration_s * scale)
        path = workdir / "bench_cycle.csv"
        save_cycle(cyc, path)
        argv += ["--cycle", str(path)]
        cycle_name = cyc.name
    out = workdir / f"sweep-n{n}"
    shown = "ebus-mc " + " ".join(argv[3:]).replace(str(workdir) + os.sep, "")
    argv += ["--out", str(out)]
    res = _run_child(argv, None, timeout_s)
    row = {"n": n, "cycle": cycle_name, "command": shown, "wall_s": res["wall_s"],
           "peak_rss_mib": res["peak_rss_mib"], "rc": res["rc"], "estimate": False}
    timings = out / "timings.json"
    if timings.is_file():
        row["timings"] = json.loads(timings.read_text())
    samples = out / "samples.parquet"
    if samples.is_file():
        row["samples_parquet_mib"] = samples.stat().st_size / MIB
    if res["rc"] != 0 or res["timed_out"]:
        row["status"] = "error"
        row["note"] = (f"timed out after {timeout_s:.0f} s" if res["timed_out"] else
                       f"exited with {res['rc']}: {res['stderr_tail'][-800:]}")
    else:
        row["status"] = "ok"
        row["rtf"] = n * _reference_cycle().duration_s * scale / res["wall_s"]
    shutil.rmtree(out, ignore_errors=True)
    return row


def estimate_sweep(rows: list[dict], n_target: int) -> dict | None:
    """Linear extrapolation of wall time and peak memory from the two largest measured sweeps."""
    ok = sorted((r for r in rows if r.get("status") == "ok" and not r.get("estimate")), key=lambda r: r["n"])
    if len(ok) < 2:
        return None
    a, b = ok[-2], ok[-1]
    dn = b["n"] - a["n"]
    if dn <= 0:
        return None
    per_mem = max((b["peak_rss_mib"] - a["peak_rss_mib"]) / dn, 0.0)
    per_time = max((b["wall_s"] - a["wall_s"]) / dn, 0.0)
    return {"n": n_target, "cycle": b["cycle"], "estimate": True, "status": "estimate",
            "wall_s": b["wall_s"] + per_time * (n_target - b["n"]),
            "peak_rss_mib": b["peak_rss_mib"] + per_mem * (n_target - b["n"]),
            "note": (f"ESTIMATE, linear from the measured sweeps n={a['n']} and n={b['n']} "
                     f"({per_mem * 1024:.2f} KiB and {per_time * 1000:.2f} ms per extra sample); "
                     "measure with --big")}


# ----------------------------------------------------------------------------------------------
# scaling fits
# ----------------------------------------------------------------------------------------------

def _slope(x, y) -> float | None:
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    if x.size < 2 or np.ptp(x) == 0:
        return None
    return float(np.polyfit(x, y, 1)[0])


def scaling_with_n(rows: list[dict]) -> dict:
    """Per configuration: log-log slope of wall time (per simulated second) against N, and where it bends."""
    out = {}
    for cfg in dict.fromkeys(r["config"] for r in rows):
        pts = sorted(((r["n"], r["run_s"] / r["cycle_s"], r["rtf"]) for r in rows
                      if r["config"] == cfg and r.get("group") == "n" and r.get("status") == "ok"),
                     key=lambda p: p[0])
        if len(pts) < 2:
            continue
        n = [p[0] for p in pts]
        cost = [p[1] for p in pts]
        rtf = [p[2] for p in pts]
        local = [{"from_n": n[i], "to_n": n[i + 1], "slope": _slope(n[i:i + 2], cost[i:i + 2])}
                 for i in range(len(n) - 1)]
        best = int(np.argmax(rtf))
        sat = next(n[i] for i in range(len(n)) if rtf[i] >= 0.9 * rtf[best])
        linear_from = next((seg["from_n"] for seg in local if seg["slope"] is not None and seg["slope"] >= 0.8), None)
        text = (f"wall time ~ N^{_slope(n, cost):.2f} over N={n[0]}..{n[-1]}; "
                + ", ".join(f"{s['from_n']}->{s['to_n']}: {s['slope']:.2f}" for s in local)
                + f". Throughput peaks at N={n[best]} ({rtf[best]:,.0f}x), within 10 % of it from N={sat}"
                + (f"; cost grows about linearly (slope >= 0.8) from N={linear_from} on" if linear_from else
                   "; still sublinear at the largest N measured"))
        out[cfg] = {"n": n, "wall_s_per_cycle_s": cost, "rtf": rtf, "slope": _slope(n, cost), "local_slopes": local,
                    "best_n": n[best], "best_rtf": rtf[best], "saturates_at_n": sat, "linear_from_n": linear_from,
                    "summary": text}
    return out


def scaling_with_length(rows: list[dict]) -> dict:
    out = {}
    for cfg in dict.fromkeys(r["config"] for r in rows if r.get("group") == "length"):
        pts = sorted({(r["cycle_s"], r["run_s"], r["n"]) for r in rows
                      if r["config"] == cfg and r.get("group") == "length" and r.get("status") == "ok"})
        if len(pts) < 2:
            continue
        L = [p[0] for p in pts]
        t = [p[1] for p in pts]
        s = _slope(L, t)
        local = [_slope(L[i:i + 2], t[i:i + 2]) for i in range(len(L) - 1)]
        out[cfg] = {"n": pts[0][2], "cycle_s": L, "run_s": t, "slope": s, "local_slopes": local,
                    "summary": (f"wall time ~ length^{s:.2f} over {L[0]:.0f}..{L[-1]:.0f} s at N={pts[0][2]} "
                                "(1 = linear; " + ", ".join(f"{x:.2f}" for x in local) + " between neighbours)")}
    return out


# ----------------------------------------------------------------------------------------------
# targets
# ----------------------------------------------------------------------------------------------

def _find(rows, **kw):
    for r in rows:
        if all(r.get(k) == v for k, v in kw.items()):
            return r
    return None


def evaluate_targets(result: dict) -> list[dict]:
    rows = result["rows"]
    ref_s = result.get("reference_cycle_s")
    out = []

    def add(key, measured, note=""):
        t = next(x for x in TARGETS if x["key"] == key)
        met = None
        if measured is not None and math.isfinite(measured):
            met = {">=": measured >= t["target"], "<=": measured <= t["target"], "<": measured < t["target"]}[t["op"]]
        out.append({**t, "measured": measured, "met": met, "note": note})

    def cyc_note(r):
        if r is None:
            return "not measured in this run"
        bits = [f"on {r['device']['platform']} ({r['device']['count']} device(s))"] if r.get("device") else []
        if ref_s and r.get("cycle_s") and abs(r["cycle_s"] - ref_s) > 1.0:
            bits.append(f"measured on a {r['cycle_s']:.0f} s cycle, not the full {ref_s:.0f} s reference")
        if r.get("status") not in ("ok", None):
            bits.append(r.get("note", r.get("status")))
        return "; ".join(bits)

    default = next((r["config"] for r in rows if r.get("default")), config_label("semi-implicit", DEFAULT_DT))
    r = _find(rows, config=default, kind="batched", n=4096, group="n")
    add("default_n4096_rtf", r.get("rtf") if r and r.get("status") == "ok" else None, cyc_note(r))
    r = _find(rows, config=config_label("rk4", 0.001), kind="batched", n=1024, group="n")
    add("rk4_1ms_n1024_rtf", r.get("rtf") if r and r.get("status") == "ok" else None, cyc_note(r))
    r = _find(rows, config=default, kind="one-sample")
    ok = r is not None and r.get("status") == "ok"
    add("one_sample_rtf", r.get("rtf") if ok else None, cyc_note(r))
    add("one_sample_compile_s", r.get("compile_s") if ok else None, cyc_note(r))
    sw = [s for s in result.get("sweeps", []) if s.get("n") == 10000 and s.get("cycle") == "reference"]
    s = sw[0] if sw else None
    add("sweep_10000_s", s.get("wall_s") if s and s.get("status") == "ok" else None,
        "not run in this mode" if s is None else s.get("command", ""))
    big = result.get("sweep_100k")
    mem = big.get("peak_rss_mib") / 1024.0 if big and big.get("peak_rss_mib") is not None else None
    add("sweep_100k_gib", mem, "not run (use --big) and no estimate in this mode" if big is None else
        big.get("note") or "measured with --big")
    for t in out:
        if t["key"] == "sweep_100k_gib" and big is not None:
            t["estimate"] = bool(big.get("estimate"))
    return out


# ----------------------------------------------------------------------------------------------
# FASTSim
# ----------------------------------------------------------------------------------------------

def _fastsim_python() -> tuple[str | None, str]:
    env = os.environ.get(FASTSIM_PYTHON_ENV)
    if env:
        return env, f"${FASTSIM_PYTHON_ENV}"
    import importlib.util

    if importlib.util.find_spec("fastsim") is not None:
        return sys.executable, "this Python"
    return None, ""


def fastsim_inputs(cycle, params, ours: dict | None) -> dict:
    """The reference bus in FASTSim's terms (and how each value was matched)."""
    from .cycles.core import grade_at, position_m

    v, b, env, aux = params.vehicle, params.battery, params.environment, params.auxiliary
    f = lambda x: float(np.asarray(x))
    tyre = f(v.tyre_radius_m)
    inertia_mass = f(v.inertia_kgm2) * (f(v.gear_ratio) / tyre) ** 2  # kg, the model's J (i/r)^2 term
    rho = f(env.air_pressure_pa) / (f(env.air_gas_constant) * (f(env.ambient_temperature_c) + 273.15))
    duration = cycle.duration_s
    if ours and ours.get("aux_energy_kwh") is not None:
        aux_w = ours["aux_energy_kwh"] * 3.6e6 / duration
        aux_src = "our nominal run's mean auxiliary power (same aux energy)"
    else:
        aux_w = f(aux.constant_power_w)
        aux_src = "auxiliary.constant_power_w"
    # battery: one constant efficiency equal to our nominal run's throughput efficiency
    eta_batt, batt_src = 0.98, "assumption 0.98 (no nominal run available)"
    batt_keys = ("loss_battery_kwh", "battery_energy_out_kwh", "regen_energy_kwh")
    if ours and all(ours.get(k) is not None for k in batt_keys):
        thru = ours["battery_energy_out_kwh"] + ours["regen_energy_kwh"]
        if thru > 0:
            eta_batt = 1.0 - ours["loss_battery_kwh"] / thru
            batt_src = "1 - battery loss / battery throughput of our nominal run"
    # motor + inverter: one constant efficiency equal to our nominal run's, on the throughput through them
    eta_em, em_src = 0.9, "0.9, the model's own motor+inverter figure for the BMS derating"
    if ours and all(ours.get(k) is not None for k in ("loss_copper_kwh", "loss_inverter_kwh", "battery_energy_out_kwh",
                                                      "regen_energy_kwh", "aux_energy_kwh")):
        dc_thru = ours["battery_energy_out_kwh"] + ours["regen_energy_kwh"] - ours["aux_energy_kwh"]
        if dc_thru > 0:
            eta_em = 1.0 - (ours["loss_copper_kwh"] + ours["loss_inverter_kwh"]) / dc_thru
            em_src = "1 - (copper + inverter loss) / electrical throughput of our nominal run"
    pos = position_m(cycle)
    grade = grade_at(cycle, pos)
    energy_j = f(b.cells_series) * f(b.cells_parallel) * f(b.cell_capacity_ah) * 3600.0 * f(b.cell_nominal_voltage_v)
    return {
        "time_s": np.asarray(cycle.time_s, float).tolist(), "speed_mps": np.asarray(cycle.speed_mps, float).tolist(),
        "grade": np.asarray(grade, float).tolist(), "ambient_k": f(env.ambient_temperature_c) + 273.15,
        "mass_kg": f(v.mass_kg), "drag_coefficient": f(v.drag_coefficient), "frontal_area_m2": f(v.frontal_area_m2),
        "rolling_resistance": f(v.rolling_resistance), "tyre_radius_m": tyre, "inertia_mass_kg": inertia_mass,
        "gear_efficiency": f(v.gear_efficiency), "motor_efficiency": eta_em, "battery_efficiency": eta_batt,
        "motor_power_w": f(params.motor.max_power_w), "battery_energy_j": energy_j, "initial_soc": f(b.initial_soc),
        "aux_power_w": aux_w, "air_density": rho,
        "matched": {"mass_kg": "vehicle.mass_kg",
                    "drag_coefficient": "vehicle.drag_coefficient, scaled by our air density / FASTSim's "
                                        "(FASTSim fixes its own rho)",
                    "frontal_area_m2": "vehicle.frontal_area_m2",
                    "rolling_resistance": "vehicle.rolling_resistance", "tyre_radius_m": "vehicle.tyre_radius_m",
                    "wheel_inertia": "vehicle.inertia_kgm2 (i/r)^2 as 4 wheels' inertia",
                    "gear_efficiency": "vehicle.gear_efficiency (transmission)",
                    "motor_efficiency": em_src, "battery_efficiency": batt_src, "aux_power_w": aux_src,
                    "motor_power_w": "motor.max_power_w, raised to 1 MW in FASTSim (see benchmarks/README.md)",
                    "battery_energy_j": "cells_series x cells_parallel x Ah x nominal cell voltage",
                    "grade": "grade by position looked up at the commanded position of each time sample"},
    }


def _fastsim_main() -> None:
    """Runs in a Python with fastsim (no JAX needed): payload on stdin, one JSON line on stdout."""
    import warnings

    warnings.filterwarnings("ignore")
    import fastsim as fsim

    pay = json.loads(sys.stdin.read())
    todict = lambda o: o.to_dict()
    fromdict = lambda cls, d: cls.from_dict(d)
    veh_d = todict(fsim.Vehicle.from_resource("2022_Renault_Zoe_ZE50_R135.yaml"))
    bev = veh_d["pt_type"]["BEV"]
    # a flat efficiency curve: constant motor+inverter efficiency (the input-side grid is output / eta)
    eta = pay["motor_efficiency"]
    em = bev["em"]
    grid = list(em["eff_interp_achieved"]["data"]["grid"][0]["data"])
    em["eff_interp_achieved"]["data"]["values"]["data"] = [eta] * len(grid)
    em["eff_interp_at_max_input"]["data"]["grid"][0]["data"] = [x / eta for x in grid]
    em["eff_interp_at_max_input"]["data"]["values"]["data"] = [eta] * len(grid)
    # FASTSim 3.1 stops with "edrv charge power exceeds max charge power" when braking asks more than the
    # motor's rating instead of sending the rest to the friction brakes, so the rating is raised until it
    # never binds (the reference cycle stays inside the bus's limits in our model too)
    em["pwr_out_max_watts"] = max(pay["motor_power_w"], pay.get("fastsim_motor_power_w", 1.0e6))
    bev["res"]["eff_interp"] = {"Constant": pay["battery_efficiency"]}
    bev["res"]["energy_capacity_joules"] = pay["battery_energy_j"]
    bev["res"]["state"]["soc"] = pay["initial_soc"]
    bev["transmission"]["eff_interp"] = pay["gear_efficiency"]
    ch = veh_d["chassis"]
    ch["frontal_area_square_meters"] = pay["frontal_area_m2"]
    ch["wheel_rr_coef"] = pay["rolling_resistance"]
    ch["wheel_radius_meters"] = pay["tyre_radius_m"]
    ch["num_wheels"] = 4
    ch["wheel_inertia_kilogram_square_meters"] = pay["inertia_mass_kg"] * pay["tyre_radius_m"] ** 2 / 4
    ch["glider_mass_kilograms"] = None
    ch["cargo_mass_kilograms"] = None
    veh_d["mass_kilograms"] = pay["mass_kg"]
    veh_d["pwr_aux_base_watts"] = pay["aux_power_w"]
    veh_d["name"] = "ebus-mc reference bus (matched)"

    def make_cycle(dt_s):
        t = np.asarray(pay["time_s"])
        v = np.asarray(pay["speed_mps"])
        g = np.asarray(pay["grade"])
        if dt_s is not None:
            tt = np.arange(0.0, t[-1] + 1e-9, dt_s)
            v, g, t = np.interp(tt, t, v), np.interp(tt, t, g), tt
        return fromdict(fsim.Cycle, {"time_seconds": t.tolist(), "speed_meters_per_second": v.tolist(),
                                     "grade": g.tolist(), "temp_amb_air_kelvin": [pay["ambient_k"]] * len(t)})

    def once(cyc, veh):
        t0 = time.perf_counter()
        sd = fsim.SimDrive(veh, cyc)
        t1 = time.perf_counter()
        sd.walk()
        t2 = time.perf_counter()
        return sd, t1 - t0, t2 - t1

    out = {"fastsim": getattr(fsim, "__version__", "?"), "runs": []}
    for label, dt_s in (("1 s steps (FASTSim's usual)", 1.0), ("cycle's own samples", None)):
        cyc = make_cycle(dt_s)
        # FASTSim uses its own air density: scale Cd so the drag force matches ours
        ch["drag_coef"] = pay["drag_coefficient"]
        veh = fromdict(fsim.Vehicle, veh_d)
        sd, _, _ = once(cyc, veh)
        rho_fs = float(todict(sd)["veh"]["state"]["air_density_kilograms_per_cubic_meter"])
        ch["drag_coef"] = pay["drag_coefficient"] * pay["air_density"] / rho_fs
        veh = fromdict(fsim.Vehicle, veh_d)
        times = []
        for _ in range(int(pay.get("repeats", 20))):
            sd, t_build, t_walk = once(cyc, veh)
            times.append((t_build, t_walk))
        d = todict(sd)
        vs = d["veh"]["state"]
        res = d["veh"]["pt_type"]["BEV"]["res"]["state"]
        dist_km = vs["dist_meters"] / 1000.0
        e_kwh = res["energy_out_electrical_joules"] / 3.6e6
        walk = float(np.median([w for _, w in times]))
        total = float(np.median([b + w for b, w in times]))
        out["runs"].append({
            "label": label, "steps": int(cyc.len()),
            "walk_s": walk, "build_and_walk_s": total, "repeats": len(times),
            "rtf": float(pay["time_s"][-1]) / total, "energy_per_km_kwh": e_kwh / max(dist_km, 1e-9),
            "distance_km": dist_km, "battery_energy_kwh": e_kwh, "aux_energy_kwh": res["energy_aux_joules"] / 3.6e6,
            "trace_met": bool(vs.get("cyc_met_overall", True)), "fastsim_air_density": rho_fs,
            "drag_coef_used": ch["drag_coef"], "final_soc": res["soc"]})
    sys.stdout.write(MARK + json.dumps(out) + "\n")


def run_fastsim(cycle, params, ours: dict | None, progress: Callable[[str], None]) -> dict:
    py, where = _fastsim_python()
    if py is None:
        return {"status": "not installed",
                "message": ("FASTSim is not installed for this Python: `pip install 'ebus-mc[peers]'` "
                            f"(fastsim>=3), or set {FASTSIM_PYTHON_ENV} to a Python that has it; skipped")}
    pay = fastsim_inputs(cycle, params, ours)
    matched = pay.pop("matched")
    progress(f"FASTSim ({where}: {py}) on {cycle.name} ...")
    src = str(Path(__file__).resolve().parents[1])
    code = f"import sys; sys.path.insert(0, {src!r}); from ebus_mc.bench import _fastsim_main; _fastsim_main()"
    res = _run_child([py, "-c", code], json.dumps(pay), 600.0)
    msg = next((json.loads(l[len(MARK):]) for l in res["lines"] if l.startswith(MARK)), None)
    if res["rc"] != 0 or msg is None:
        return {"status": "error", "python": py,
                "message": f"FASTSim run failed (rc {res['rc']}): {res['stderr_tail'][-1500:]}"}
    return {"status": "ok", "python": py, "version": msg["fastsim"], "cycle": cycle.name,
            "cycle_s": cycle.duration_s, "runs": msg["runs"], "matched": matched,
            "ours_energy_per_km_kwh": (ours or {}).get("energy_per_km_kwh"),
            "inputs": {k: v for k, v in pay.items() if k not in ("time_s", "speed_mps", "grade")}}


# ----------------------------------------------------------------------------------------------
# the whole benchmark
# ----------------------------------------------------------------------------------------------

def _stderr_progress(msg: str) -> None:
    sys.stderr.write(msg + "\n")
    sys.stderr.flush()


def run_benchmark(*, quick: bool = False, out_dir: str | Path | None = DEFAULT_OUT, peers: bool = False,
                  big: bool = False, sweep: bool = True, configs: tuple | None = None,
                  n_values: tuple | None = None, cycle_seconds: float | None = None,
                  scaling_seconds: tuple | None = None, scaling_n: int | None = None, sweep_n: tuple | None = None,
                  sweep_seconds: float | None = None, repeats: int | None = None,
                  progress: Callable[[str], None] | None = _stderr_progress) -> dict:
    """Run the benchmark; returns the result dict (also written as JSON, with the PNG, to ``out_dir``).

    ``quick`` is a subset on a shorter cycle (about a minute on 2 cores). The
    keyword overrides shrink or change any mode (tests use a few seconds of
    cycle): ``cycle_seconds`` the cycle every point starts from,
    ``scaling_seconds`` / ``scaling_n`` the cycle lengths (empty: none) and N of the length scaling,
    ``sweep_n`` / ``sweep_seconds`` the end-to-end sweeps (``sweep=False``: none).
    """
    progress = progress or (lambda m: None)
    mode = QUICK if quick else FULL
    ref = _reference_cycle()
    ref_s = ref.duration_s
    if cycle_seconds is not None:
        mode = dataclasses.replace(mode, cycle_scale=float(cycle_seconds) / ref_s)
    if scaling_seconds is not None:
        mode = dataclasses.replace(mode, scaling_scales=tuple(float(s) / ref_s for s in scaling_seconds))
    if scaling_n is not None:
        mode = dataclasses.replace(mode, scaling_n=int(scaling_n))
    if sweep_n is not None:
        mode = dataclasses.replace(mode, sweep_n=tuple(sweep_n))
    if sweep_seconds is not None:
        mode = dataclasses.replace(mode, sweep_scale=float(sweep_seconds) / ref_s)
    if repeats is not None:
        mode = dataclasses.replace(mode, repeats=int(repeats))
    plans = configs or mode.configs
    t_start = time.perf_counter()
    result: dict = {"schema": SCHEMA, "mode": mode.name,
                    "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                    "argv": sys.argv, "machine": machine_info(), "reference_cycle_s": ref_s,
                    "reference_points": REFERENCE_POINTS, "rows": [], "workers": [], "sweeps": [], "notes": []}
    progress(f"ebus-mc bench ({mode.name}): {len(plans)} configuration(s), cycle "
             f"{ref_s * mode.cycle_scale:.0f} s of the {ref_s:.0f} s reference")

    # one subprocess per configuration (quick mode: the non-default ones share one); the default one also
    # measures the cycle-length scaling
    groups: list[tuple[str, list[dict]]] = []
    for plan in plans:
        jobs = _jobs_for(plan, mode, n_values, mode.cycle_scale * plan.scale_factor)
        if plan.default and mode.scaling_scales:
            have = {j["scale"] for j in jobs if j["kind"] == "batched" and j["n"] == mode.scaling_n}
            jobs += _scaling_jobs(plan, mode, tuple(s for s in mode.scaling_scales
                                                    if all(abs(s - h) > 1e-9 for h in have)), mode.scaling_n)
        if mode.share_worker and not plan.default and groups and groups[-1][0] != "default":
            groups[-1] = (groups[-1][0] + " + " + plan.label, groups[-1][1] + jobs)
        else:
            groups.append(("default" if plan.default else plan.label, jobs))
    for name, jobs in groups:
        label = next((p.label for p in plans if p.default), name) if name == "default" else name
        progress(f"{label}: {len(jobs)} point(s) in a fresh process")
        rows, info = run_worker(jobs, mode.worker_timeout_s, progress)
        info["configs"] = label
        result["workers"].append(info)
        result["rows"].extend(rows)
        if "devices" in info and "jax_devices" not in result["machine"]:
            result["machine"]["jax_devices"] = info["device"] | {"count": info["devices"]}
            result["machine"]["xla_flags_workers"] = info.get("xla_flags")
    # the length scaling reuses the N-series point at the scaling N and the full length
    for r in list(result["rows"]):
        if (r.get("default") and r.get("group") == "n" and r.get("n") == mode.scaling_n and r.get("status") == "ok"
                and not r.get("cropped")):
            result["rows"].append({**r, "group": "length", "reused": True})

    # end-to-end sweeps
    if sweep and mode.sweep_n:
        with tempfile.TemporaryDirectory(prefix="ebus-mc-bench-") as tmp:
            for n in mode.sweep_n:
                progress(f"sweep -n {n} end to end (subprocess) ...")
                row = run_sweep_e2e(n, mode.sweep_scale, mode.sweep_timeout_s, Path(tmp))
                progress(f"  sweep -n {n}: {row['wall_s']:.1f} s wall, peak {row['peak_rss_mib'] or 0:,.0f} MiB, "
                         f"{row['status']}")
                result["sweeps"].append(row)
            if big:
                progress("sweep -n 100000 end to end (subprocess; long) ...")
                row = run_sweep_e2e(100_000, 1.0, 4 * 3600.0, Path(tmp))
                row["note"] = "measured (--big)"
                result["sweep_100k"] = row
                result["sweeps"].append(row)
    if "sweep_100k" not in result and mode.sweep_scale == 1.0:
        est = estimate_sweep(result["sweeps"], 100_000)
        if est is not None:
            result["sweep_100k"] = est

    # peers
    if peers:
        from .params import load_params

        one = next((r for r in result["rows"] if r.get("default") and r["kind"] == "one-sample"
                    and r.get("status") == "ok"), None)
        cyc = cycle_of_duration(ref, one["cycle_s"]) if one else cycle_of_duration(ref, ref_s * mode.cycle_scale)
        result["peers"] = run_fastsim(cyc, load_params(), (one or {}).get("scalars"), progress)
        for run in result["peers"].get("runs", []):
            progress(f"  FASTSim {run['label']}: {run['build_and_walk_s'] * 1000:.1f} ms a run, RTF {run['rtf']:,.0f}, "
                     f"{run['energy_per_km_kwh']:.3f} kWh/km")
        if result["peers"]["status"] != "ok":
            progress("  " + result["peers"]["message"])
    else:
        result["peers"] = {"status": "not run", "message": "run with --peers to measure FASTSim on the same cycle"}

    result["scaling"] = {"with_n": scaling_with_n(result["rows"]), "with_cycle_length":
                         scaling_with_length(result["rows"])}
    result["targets"] = evaluate_targets(result)
    result["machine"]["load_average_end"] = _loadavg()
    result["total_s"] = time.perf_counter() - t_start
    result["notes"] += [
        "RTF = samples x simulated seconds / wall seconds, after compilation (median of the timed runs; "
        "rtf_best from the fastest run, a better guide on a shared machine; targets use the median).",
        "Batched rows run engine.run_batch (vmap, each chunk split into one shard per worker thread run at "
        "the same time, chunks as in a sweep; "
        "results copied to the host); a batch is padded to whole chunks of the engine's lane quantum ('lanes'), "
        "the RTF counts only the N real samples.",
        "Peak memory = ru_maxrss of the configuration's own process after the point (points run N ascending).",
        "The machine may be shared: see load_average_start/end; timings vary 25-30 % run to run.",
    ]
    if out_dir is not None:
        result["files"] = write_outputs(result, Path(out_dir))
    return result


# ----------------------------------------------------------------------------------------------
# output: JSON, PNG, tables
# ----------------------------------------------------------------------------------------------

def write_outputs(result: dict, out_dir: Path) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = result["created"].replace(":", "").replace("-", "")[:15]
    base = f"bench-{result['mode']}-{stamp}"
    files = {"json": str(out_dir / f"{base}.json"), "png": str(out_dir / f"{base}.png"),
             "latest_json": str(out_dir / f"latest-{result['mode']}.json"),
             "latest_png": str(out_dir / f"latest-{result['mode']}.png")}
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8.5, 5.5))
        plot_rtf(result, ax=ax)
        fig.tight_layout()
        fig.savefig(files["png"], dpi=130)
        plt.close(fig)
        shutil.copyfile(files["png"], files["latest_png"])
    except Exception as e:  # the JSON matters more than the picture
        result["notes"].append(f"plot not written: {type(e).__name__}: {e}")
        files.pop("png")
        files.pop("latest_png")
    files["md"] = str(out_dir / f"{base}.md")
    files["latest_md"] = str(out_dir / f"latest-{result['mode']}.md")
    result["files"] = files
    md = to_markdown(result)
    Path(files["md"]).write_text(md)
    Path(files["latest_md"]).write_text(md)
    text = json.dumps(result, indent=2, default=_json_default, allow_nan=False) + "\n" if _finite_json(result) else \
        json.dumps(_nan_to_none(result), indent=2, default=_json_default) + "\n"
    Path(files["json"]).write_text(text)
    Path(files["latest_json"]).write_text(text)
    return files


def _finite_json(obj) -> bool:
    try:
        json.dumps(obj, default=_json_default, allow_nan=False)
        return True
    except ValueError:
        return False


def _nan_to_none(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nan_to_none(v) for v in obj]
    return obj


def plot_rtf(result: dict, ax=None):
    """Log-log real-time factor against N per configuration, with the reference points; returns the Axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots()
    rows = result["rows"]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, cfg in enumerate(dict.fromkeys(r["config"] for r in rows)):
        c = colours[i % len(colours)]
        pts = sorted((r for r in rows if r["config"] == cfg and r.get("group") == "n" and r.get("status") == "ok"),
                     key=lambda r: r["n"])
        dev = next((r["device"]["platform"] for r in rows if r["config"] == cfg and r.get("device")), "")
        if pts:
            ax.plot([r["n"] for r in pts], [r["rtf"] for r in pts], "-o", color=c, label=f"{cfg} ({dev})")
            crop = [r for r in pts if r.get("cropped")]
            if crop:
                ax.plot([r["n"] for r in crop], [r["rtf"] for r in crop], "o", mfc="white", color=c)
        est = [r for r in rows if r["config"] == cfg and r.get("status") == "skipped" and r.get("rtf_estimate")]
        if est:
            ax.plot([r["n"] for r in est], [r["rtf_estimate"] for r in est], "x", color=c, ms=8)
        one = next((r for r in rows if r["config"] == cfg and r["kind"] == "one-sample" and r.get("status") == "ok"),
                   None)
        if one:
            ax.plot([1], [one["rtf"]], "*", color=c, ms=11, label=None if pts else f"{cfg} ({dev}), one sample")
    refs = [(p["rtf"], p["label"] + " (cited)" if p["key"] != "paper" else p["label"]) for p in REFERENCE_POINTS]
    peers = result.get("peers") or {}
    if peers.get("status") == "ok" and peers.get("runs"):
        run = peers["runs"][0]
        refs.append((run["rtf"], f"FASTSim {peers.get('version', '')} measured here ({run['label']}), one run"))
    styles = [":", "--", "-.", (0, (1, 1)), (0, (5, 1))]
    for j, (rtf, label) in enumerate(refs):
        ax.axhline(rtf, color="grey" if j < 3 else "black", ls=styles[j % len(styles)], lw=1.2,
                   label=f"{label}: {rtf:,.0f}x" if rtf >= 100 else f"{label}: {rtf:.3g}x")
    ax.axhline(1e6, color="tab:red", lw=0.8, alpha=0.5, label="target: default, N=4096, 1,000,000x")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("samples in the batch N")
    ax.set_ylabel("aggregate real-time factor (samples x simulated s / wall s)")
    m = result.get("machine", {})
    ax.set_title(f"ebus-mc bench ({result.get('mode')}): {m.get('cpu_model', '')}, {m.get('cores')} cores, "
                 f"load {m.get('load_average_start', ['?'])[0]} at start\n"
                 "star: one sample unbatched; hollow: cropped cycle; x: skipped, estimate", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return ax


def to_markdown(result: dict) -> str:
    """The result as Markdown tables (what benchmarks/README.md shows)."""
    m = result["machine"]
    dev = m.get("jax_devices", {})
    lines = [f"Run {result['created']} ({result['mode']} mode, {result.get('total_s', 0) / 60:.1f} min): "
             f"{m['cpu_model']} ({', '.join(m.get('cpu_flags', []))}), {m['cores']} cores, {m.get('memory_gib')} GiB, "
             f"{m['platform']}, Python {m['python']}, jax {m['versions'].get('jax')} / jaxlib "
             f"{m['versions'].get('jaxlib')}, {dev.get('count')} JAX device(s) of kind {dev.get('platform')} "
             f"(XLA_FLAGS `{m.get('xla_flags_workers') or m.get('xla_flags')}`; time-step loops as one kernel: "
             f"{'yes' if _loop_kernels(m) else 'no'}); load average "
             f"{m.get('load_average_start')} at the start, {m.get('load_average_end')} at the end.", "",
             "| configuration | kind | N (lanes) | cycle s | device | compile s | run s (median) | RTF | best RTF | "
             "sample-steps/s | peak RSS MiB | status |",
             "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---|"]
    for r in result["rows"]:
        if r.get("reused"):
            continue
        d = r.get("device") or {}
        status = _row_status(r, short=False)
        if r.get("status") == "nan":
            status = f"**NaN: {r.get('nan_samples')}/{r['n']} samples flagged**"
        n_text = f"{r['n']}" + (f" ({r['lanes']})" if r.get("lanes") and r["lanes"] != r["n"] else "")
        lines.append(f"| {r['config']} | {r['kind']} | {n_text} | {_fmt(r.get('cycle_s'))} | "
                     f"{_device_text(d)} | {_fmt(r.get('compile_s'), '.2f')} | "
                     f"{_fmt(r.get('run_s'), '.3f')} | {_fmt(r.get('rtf'))} | {_fmt(r.get('rtf_best'))} | "
                     f"{_fmt(r.get('sample_steps_per_s'), '.3g')} | "
                     f"{_fmt(r.get('peak_rss_mib'))} | {status} |")
    sc = result.get("scaling", {})
    if sc.get("with_n") or sc.get("with_cycle_length"):
        lines += ["", "Cost scaling (log-log slopes of wall time per simulated second):", ""]
        lines += [f"- with N, {cfg}: {s['summary']}" for cfg, s in sc.get("with_n", {}).items()]
        lines += [f"- with cycle length, {cfg}: {s['summary']}" for cfg, s in sc.get("with_cycle_length", {}).items()]
    sweeps = list(result.get("sweeps", []))
    if result.get("sweep_100k") and result["sweep_100k"].get("estimate"):
        sweeps.append(result["sweep_100k"])
    if sweeps:
        lines += ["", "| end-to-end sweep | cycle | wall s | of which run s | peak RSS MiB | note |",
                  "|---:|---|---:|---:|---:|---|"]
        for s in sweeps:
            lines.append(f"| {s['n']:,} | {s.get('cycle', '')} | {_fmt(s.get('wall_s'), '.1f')} | "
                         f"{_fmt((s.get('timings') or {}).get('run_s'), '.1f')} | {_fmt(s.get('peak_rss_mib'))} | "
                         f"{s.get('note', s.get('status', ''))} |")
    p = result.get("peers") or {}
    if p.get("status") == "ok":
        lines += ["", f"FASTSim {p.get('version')} on the same {p['cycle_s']:.0f} s cycle, matched bus "
                  f"(ours, one sample: {_fmt(p.get('ours_energy_per_km_kwh'), '.3f')} kWh/km):", "",
                  "| FASTSim run | steps | ms a run | RTF | kWh/km |", "|---|---:|---:|---:|---:|"]
        for run in p["runs"]:
            lines.append(f"| {run['label']} | {run.get('steps')} | {_fmt(run['build_and_walk_s'] * 1000, '.1f')} | "
                         f"{_fmt(run['rtf'])} | {_fmt(run['energy_per_km_kwh'], '.3f')} |")
    else:
        lines += ["", f"FASTSim: {p.get('status')}: {p.get('message', '')}"]
    lines += ["", "| issue 5 target | goal | measured | met | note |", "|---|---|---:|---|---|"]
    for t in result.get("targets", []):
        met = {True: "yes", False: "**no**", None: "not measured"}[t["met"]]
        if t.get("estimate") and t["met"] is not None:
            met += " (estimate)"
        lines.append(f"| {t['what']} | {t['op']} {t['target']:,g} | {_fmt(t['measured'], ',.3g')} | {met} | "
                     f"{t.get('note', '')} |")
    return "\n".join(lines) + "\n"


def _row_status(r: dict, short: bool) -> str:
    """A row's status text for the Markdown (long) and terminal (short) tables."""
    status = r.get("status", "")
    if r.get("cropped"):
        status += " (crop)" if short else " (cropped cycle)"
    if status.startswith("skipped"):
        status += (", est. " if short else ", estimate ") + f"{_fmt(r.get('rtf_estimate'))}x"
    if r.get("group") == "length":
        status += " [length scaling]"
    return status


def _fmt(x, spec=",.0f", none="-"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return none
    return format(x, spec)


def print_tables(result: dict, console=None) -> None:
    from rich.console import Console
    from rich.table import Table

    c = console or Console(width=None if sys.stdout.isatty() else 160)
    m = result["machine"]
    dev = m.get("jax_devices", {})
    c.print(f"[bold]ebus-mc bench ({result['mode']})[/bold]  {m['cpu_model']}, {m['cores']} cores, "
            f"{m.get('memory_gib')} GiB, jax {m['versions'].get('jax')}/jaxlib {m['versions'].get('jaxlib')}, "
            f"devices: {dev.get('count')} x {dev.get('platform')} ({dev.get('kind')}); "
            f"loop kernels {'on' if _loop_kernels(m) else 'off'}; "
            f"load {m.get('load_average_start')} -> {m.get('load_average_end')}")
    t = Table(title="speed (RTF = samples x simulated s / wall s)")
    for col in ("configuration", "kind", "N", "cycle s", "device", "compile s", "run s", "RTF", "best RTF",
                "sample-steps/s", "peak MiB", "status"):
        t.add_column(col, justify="left" if col in ("configuration", "kind", "status", "device") else "right",
                     no_wrap=col != "status")
    for r in result["rows"]:
        if r.get("group") == "length" and r.get("reused"):
            continue
        d = r.get("device") or {}
        status = _row_status(r, short=True)
        kind = {"one-sample": "one", "batched": "batch"}.get(r["kind"], r["kind"])
        n_text = str(r["n"]) + (f" ({r['lanes']} lanes)" if r.get("lanes") and r["lanes"] != r["n"] else "")
        t.add_row(r["config"], kind, n_text, _fmt(r.get("cycle_s")), _device_text(d),
                  _fmt(r.get("compile_s"), ".2f"), _fmt(r.get("run_s"), ".3f"), _fmt(r.get("rtf")),
                  _fmt(r.get("rtf_best")), _fmt(r.get("sample_steps_per_s"), ".3g"), _fmt(r.get("peak_rss_mib")),
                  status)
    c.print(t)
    sc = result.get("scaling", {})
    for cfg, s in sc.get("with_n", {}).items():
        c.print(f"[bold]cost vs N[/bold], {cfg}: {s['summary']}")
    for cfg, s in sc.get("with_cycle_length", {}).items():
        c.print(f"[bold]cost vs cycle length[/bold], {cfg}: {s['summary']}")
    if result.get("sweeps") or result.get("sweep_100k"):
        t = Table(title="end-to-end sweeps (subprocess wall time and peak memory)")
        for col in ("n", "cycle", "wall s", "run s", "peak MiB", "status / note"):
            t.add_column(col, justify="right" if col not in ("cycle", "status / note") else "left")
        rows = list(result.get("sweeps", []))
        if result.get("sweep_100k") and result["sweep_100k"].get("estimate"):
            rows.append(result["sweep_100k"])
        for s in rows:
            t.add_row(str(s["n"]), s.get("cycle", ""), _fmt(s.get("wall_s"), ".1f"),
                      _fmt((s.get("timings") or {}).get("run_s"), ".1f"), _fmt(s.get("peak_rss_mib")),
                      s.get("status", "") + (f": {s['note']}" if s.get("note") else ""))
        c.print(t)
    p = result.get("peers") or {}
    if p.get("status") == "ok":
        t = Table(title=f"FASTSim {p.get('version')} on the same cycle ({p['cycle_s']:.0f} s), matched bus")
        for col in ("run", "steps", "ms a run", "RTF", "kWh/km", "ours kWh/km"):
            t.add_column(col, justify="right" if col != "run" else "left")
        for run in p["runs"]:
            t.add_row(run["label"], str(run.get("steps")), _fmt(run["build_and_walk_s"] * 1000, ".1f"),
                      _fmt(run["rtf"]),
                      _fmt(run["energy_per_km_kwh"], ".3f"), _fmt(p.get("ours_energy_per_km_kwh"), ".3f"))
        c.print(t)
    else:
        c.print(f"peers: {p.get('status')}: {p.get('message', '')}")
    t = Table(title="issue 5 targets")
    for col in ("target", "goal", "measured", "met", "note"):
        t.add_column(col)
    for x in result.get("targets", []):
        met = {True: "[green]yes[/green]", False: "[red]no[/red]", None: "not measured"}[x["met"]]
        if x.get("estimate") and x["met"] is not None:
            met += " (estimate)"
        t.add_row(x["what"], f"{x['op']} {x['target']:,g}", _fmt(x["measured"], ",.3g"), met, x.get("note", ""))
    c.print(t)
    if result.get("files"):
        png = result["files"].get("png")
        c.print(f"JSON: {result['files']['json']}" + (f"\nPNG:  {png}" if png else ""))


def main(*, quick=False, as_json=False, out_dir=DEFAULT_OUT, peers=False, big=False, sweep=True, configs=None,
         n_values=None, cycle_seconds=None) -> dict:
    """Entry of the CLI and of benchmarks/run_bench.py (string options parsed here)."""
    result = run_benchmark(quick=quick, out_dir=out_dir, peers=peers, big=big, sweep=sweep,
                           configs=parse_configs(configs) if isinstance(configs, str) else configs,
                           n_values=parse_n_values(n_values) if isinstance(n_values, str) else n_values,
                           cycle_seconds=cycle_seconds)
    if as_json:
        sys.stdout.write(json.dumps(_nan_to_none(result), default=_json_default) + "\n")
    else:
        print_tables(result)
    return result


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "_worker":
        _worker_main()
    else:
        sys.stderr.write("usage: ebus-mc bench [--quick] [--json] [--out DIR] [--peers] [--big]\n")
        sys.exit(2)
