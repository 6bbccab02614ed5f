"""Monte Carlo sweeps: sample a noise spec, run it in batched chunks, write a results folder.

The folder (see docs/INTERFACES.md):
  samples.parquet   one row per sample: factor values, every scalar output, status
  summary.json      statistics over the ok samples, with bootstrap intervals
  manifest.json     what was run (spec, sampler, seed, parameters, cycle + hash, versions)
  timings.json      how long it took (kept apart so reruns give identical manifests)
  traces/*.parquet  1 Hz traces of the best, worst and quantile samples
  chunks/           finished chunks; a killed sweep restarted on the same folder skips them

Samples are drawn for the whole sweep first (deterministic for the seed), so a
chunk's rows do not depend on which chunks ran before it.
"""

from __future__ import annotations

import hashlib
import json
import platform
import shutil
import time
from importlib import metadata
from pathlib import Path

import numpy as np
import pandas as pd

from . import engine
from .cycles.core import Cycle
from .model import SimConfig
from .params import BusParams, load_params, to_flat_dict
from .results import cycle_hash, summarize, write_json, write_parquet

TRACE_QUANTILES = {"p05": 0.05, "p50": 0.50, "p95": 0.95}
#: Longest synthesized mission the default chunk size is planned for (s): the cycles are drawn chunk by chunk.
MISSION_BOUND_S = 1.5 * 3600


class SweepError(RuntimeError):
    pass


def versions() -> dict:
    out = {"python": platform.python_version()}
    for pkg in ("ebus-mc", "jax", "jaxlib", "numpy", "pandas", "scipy", "pyarrow", "SALib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def draw_table(spec, n: int, sampler: str, seed: int) -> pd.DataFrame:
    from .noise.samplers import sample_unit

    u = sample_unit(spec.d, n, sampler, seed)
    table = spec.ppf(u)
    table.insert(0, "sample", np.arange(n, dtype=np.int64))
    return table


def model_fingerprint() -> str:
    """sha256 of the model's source and nominal data: finished chunks of another model version are
    never mixed into a resumed sweep."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted([*(root / "model").glob("*.py"), root / "data" / "nominal.toml", *(root / "physics").glob("*.py")]):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _settings(spec, cycle: Cycle, n, sampler, seed, params: BusParams, config: SimConfig, chunk: int) -> dict:
    return {
        "model_sha256": model_fingerprint(),
        "spec": spec.to_dict(), "sampler": sampler, "seed": int(seed), "n": int(n), "chunk_size": int(chunk),
        "params": to_flat_dict(params),
        "cycle": {"name": cycle.name, "source": cycle.source, "synthesized": bool(cycle.synthesized),
                  "sha256": cycle_hash(cycle), "duration_s": cycle.duration_s},
        "config": {"dt": config.dt, "integrator": config.integrator, "trace_dt": config.trace_dt},
    }


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def sweep(spec, cycle: Cycle, *, n: int = 4096, sampler: str = "sobol", seed: int = 0, out_dir: str | Path,
          params: BusParams | None = None, config: SimConfig | None = None, chunk_size: int | None = None,
          progress: bool = True, traces: bool = True, overwrite: bool = False, on_chunk=None) -> Path:
    """Run a sweep into ``out_dir`` (resuming finished chunks); returns the folder."""
    params = load_params() if params is None else params
    config = config or SimConfig()
    out = Path(out_dir)
    chunks_dir = out / "chunks"
    if overwrite and out.exists():
        shutil.rmtree(out)
    chunks_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()

    table = draw_table(spec, n, sampler, seed)
    per_sample = engine.per_sample_bytes(config, MISSION_BOUND_S if spec.has_mission else None)
    settings_file = chunks_dir / "settings.json"
    old = json.loads(settings_file.read_text()) if settings_file.exists() else None
    if chunk_size is None and old is not None:
        chunk_size = old["settings"]["chunk_size"]  # resume with the chunks already on disk
    chunk = chunk_size or engine.default_chunk_size(n, per_sample_bytes=per_sample)
    chunk = engine._round_chunk(chunk)
    settings = _settings(spec, cycle, n, sampler, seed, params, config, chunk)
    key = _hash(settings)
    if old is not None:
        if old.get("hash") != key:
            raise SweepError(f"{out}: this folder holds a different sweep (other spec, seed, n, parameters, "
                             f"cycle or chunk size); use another --out, or --overwrite to replace it")
    else:
        write_json(settings_file, {"hash": key, "settings": settings})

    starts = list(range(0, n, chunk))
    done = {s for s in starts if (chunks_dir / f"chunk_{s:08d}.parquet").is_file()}
    todo = [s for s in starts if s not in done]
    t_run = time.perf_counter()
    with _progress(progress, n, len(done) and sum(min(chunk, n - s) for s in done)) as advance:
        for s in todo:
            rows = table.iloc[s:s + chunk]
            df = engine.evaluate(spec, rows, cycle=cycle, params=params, config=config, seed=seed, chunk_size=chunk)
            write_parquet(chunks_dir / f"chunk_{s:08d}.parquet", df)
            advance(len(rows))
            if on_chunk:
                on_chunk(s, len(rows))
    t_ran = time.perf_counter()

    samples = pd.concat([pd.read_parquet(chunks_dir / f"chunk_{s:08d}.parquet") for s in starts],
                        ignore_index=True)
    samples = samples.sort_values("sample", kind="stable").reset_index(drop=True)
    write_parquet(out / "samples.parquet", samples)
    summary = summarize(samples, seed=seed)
    write_json(out / "summary.json", summary)
    manifest = {"tool": "ebus-mc", **settings, "versions": versions(),
                "machine": {"platform": platform.platform(), "processor": platform.processor(),
                            "devices": engine.n_devices()},
                "status_rules": engine.STATUS_RULES,
                "cycle_note": ("SYNTHESIZED from published route statistics, not measured data"
                               if cycle.synthesized else "as read from its file")}
    write_json(out / "manifest.json", manifest)

    t_tr = time.perf_counter()
    if traces:
        write_traces(spec, samples, table, out, cycle=cycle, params=params, config=config, seed=seed)
    t_end = time.perf_counter()
    write_json(out / "timings.json", {
        "total_s": t_end - t_start, "run_s": t_ran - t_run, "traces_s": t_end - t_tr,
        "chunks_run": len(todo), "chunks_resumed": len(done), "samples": n,
        "samples_per_s": (sum(min(chunk, n - s) for s in todo) / (t_ran - t_run)) if todo else None})
    return out


def trace_rows(samples: pd.DataFrame) -> dict[str, int]:
    """Row positions of the best, worst and quantile samples by energy per km (ok samples only)."""
    ok = samples[samples["status"] == "ok"]
    if ok.empty:
        return {}
    e = ok["energy_per_km_kwh"]
    rows = {"best": int(e.idxmin()), "worst": int(e.idxmax())}
    for label, q in TRACE_QUANTILES.items():
        target = e.quantile(q)
        rows[label] = int((e - target).abs().idxmin())
    return rows


def write_traces(spec, samples, table, out: Path, *, cycle, params, config, seed) -> None:
    rows = trace_rows(samples)
    tdir = out / "traces"
    tdir.mkdir(exist_ok=True)
    positions = {label: int(np.flatnonzero(table["sample"].to_numpy() == samples.loc[r, "sample"])[0])
                 for label, r in rows.items()}
    result = engine.trace_samples(spec, table, positions, cycle=cycle, params=params, config=config, seed=seed)
    for label, df in result.items():
        write_parquet(tdir / f"{label}.parquet", df)


class _progress:
    """A rich progress bar (samples/s, time left), or nothing."""

    def __init__(self, enabled: bool, total: int, completed: int):
        self.enabled, self.total, self.completed = enabled, total, completed

    def __enter__(self):
        if not self.enabled:
            return lambda k: None
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)

        self._p = Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(),
                           TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("left"),
                           TimeRemainingColumn(), transient=False)
        self._p.__enter__()
        self._task = self._p.add_task("sweep", total=self.total, completed=self.completed, rate="")
        self._t0 = time.perf_counter()
        self._n = 0

        def advance(k):
            self._n += k
            rate = self._n / max(time.perf_counter() - self._t0, 1e-9)
            self._p.update(self._task, advance=k, rate=f"{rate:,.0f} samples/s")

        return advance

    def __exit__(self, *exc):
        if self.enabled:
            self._p.__exit__(*exc)
        return False


__all__ = ["sweep", "draw_table", "trace_rows", "SweepError", "versions"]
