"""Network sweeps: every block of a network, N Monte Carlo samples each, trip by trip with SOC carried over.

For each block (one task: a local call or a Dask task), in order of its trips:

- factors as in ``ebus-mc block`` (``sizing.run.trip_tables``): the bus's own factors drawn once a block,
  weather, load and road once a trip, from the block's own seed (``block_seed``);
- each trip's missions from its schedule (``missions.schedule_mission``): ``variants`` missions a trip
  (seeds ``mission_seed``), sample i driving variant i mod ``variants``. The spec's ``[mission]`` table
  sets the driving style (its route fields do not apply: the trip gives them); the spec's per-sample
  mission factors (stops per km, dwell, traffic) are not used: the timetable gives them;
- the engine runs the trip on inputs padded to its length bucket (``bucket_inputs``: the length buckets of
  every run, ``model.bucket_s``), so a network compiles one executable per bucket, not per trip; the padding
  is inactive and never stepped through (``model.simulate``'s active blocks): it does not change a trip's
  outputs;
- the layover to the next trip (its scheduled departure minus this arrival; a deadhead's time counts as
  standstill) draws the auxiliaries (``layover_aux_kw``) and, at a stop with a charger (``chargers``:
  stop_id -> kW), charges by ``sizing.charging.layover`` (the rules of ``ebus-mc block``).

A trip whose mission cannot be made (the synthesizer refuses it) gets status ``no_mission`` for every
sample, and so do the block's later trips: the block counts as infeasible, it is never dropped.

Folder (resumable: a finished block is a checksummed chunk file, ``runs.store.ChunkStore``; the folder is locked
while a run holds it, as sweeps are)::

    trips.parquet          per trip and sample: block_id, position, trip_id, route_id, route_short_name,
                           direction_id, sample, variant, status, energy_kwh, energy_per_km_kwh, distance_km,
                           duration_s, peak_power_kw, soc_start, soc_end, soc_min, min_voltage_v, layover_s,
                           layover_soc_end, layover_charged_kwh
    blocks.parquet         per block and sample: block_id, sample, trips, soc_trip_end (SOC at every trip end),
                           min_soc, feasible, trips_completed, first_failing_trip, required_usable_kwh, status
    network_summary.json   per route and direction: p5/p50/p95 kWh/km and kWh per trip; per block: P(finish),
                           usable energy needed at 95/99/99.9 % with intervals, least charger power
                           (``sizing.size``)
    manifest.json, timings.json, chunks/
"""

from __future__ import annotations

# Lazy imports: start-up time (JAX, scipy, shapely, pyproj, rasterio and gtfs-kit load only when a feed is read, a mission made or a sweep run)

import dataclasses
import math
import platform
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from .day import TRIP_COLUMNS, NetworkSettings, sizing_block
from .tables import Network, NetworkError


def bucket_of(duration_s: float) -> float:
    """The duration (s) of the length bucket a trip of ``duration_s`` is padded to (``model.bucket_s``)."""
    from .. import model

    return model.bucket_s(duration_s)


def bucket_inputs(cycle, config, bucket_s: float | None = None):
    """``model.bucket_inputs``: the trip's inputs padded to its length bucket (or to ``bucket_s``), the rule
    of every run."""
    from .. import model

    return model.bucket_inputs(cycle, config, bucket_s)


def block_seed(seed: int, block_index: int) -> int:
    return int(np.random.SeedSequence([int(seed), 7919, int(block_index)]).generate_state(1)[0] % (2**31 - 1))


def mission_seed(seed: int, trip_index: int, variant: int) -> int:
    return int(np.random.SeedSequence([int(seed), 104729, int(trip_index), int(variant)]).generate_state(1)[0]
               % (2**31 - 1))


def network_spec(spec):
    """(spec without per-sample mission factors and [mission] table, the driving-style MissionFactors)."""
    from .missions import network_factors

    style = dict(spec.mission_base)
    factors = network_factors()
    if style:
        factors = dataclasses.replace(factors, **style)
    params_only = dataclasses.replace(spec, factors=tuple(f for f in spec.factors if not f.is_mission),
                                      mission_base=())
    return params_only, factors, [f.name for f in spec.factors if f.is_mission]


class _Job(NamedTuple):
    net: Network
    spec: Any
    style: Any
    schedule: Any
    params: Any
    config: Any
    n: int
    sampler: str
    seed: int
    settings: NetworkSettings
    trip_index: dict


def evaluate_trip(spec, rows: pd.DataFrame, cycles: list, variant: np.ndarray, params, config,
                  set_paths: dict, chunk: int | None = None, bucket_s: float | None = None) -> pd.DataFrame:
    """The engine's outputs for each row, sample i on ``cycles[variant[i]]`` padded to its bucket (or to
    ``bucket_s``)."""
    from .. import model
    from ..runs import engine
    from ..noise.apply import apply_factors
    from ..params import as_params

    params = as_params(params)
    n = len(rows)
    batch = apply_factors(params, rows, spec)
    for path, values in set_paths.items():
        batch = batch.replace(path, np.asarray(values, dtype=np.float64).reshape(n))
    outputs: dict[str, np.ndarray] = {}
    for v, cyc in enumerate(cycles):
        idx = np.flatnonzero(variant == v)
        if idx.size == 0:
            continue
        out = engine.run_batch(batch.take(idx), bucket_inputs(cyc, config, bucket_s), config,
                               chunk_size=chunk)
        for k, x in out.items():
            outputs.setdefault(k, np.full(n, np.nan))[idx] = x
    df = rows[["sample"]].copy()
    for k in model.SCALAR_OUTPUTS:
        df[k] = outputs[k]
    df["status"] = engine.status_column(outputs, batch.params)
    return df


def _run_block(job: _Job, item: tuple[int, str, tuple]) -> pd.DataFrame:
    """Every trip of one block for all samples, SOC carried, layovers charged: one chunk file."""
    from ..cycles.synth.factors import MissionFactorError
    from ..runs.engine import round_chunk
    from ..sizing.charging import layover
    from ..sizing.blocks import factor_scopes
    from ..sizing.run import block_pack, trip_tables
    from .missions import schedule_mission

    b_index, block_id, trip_ids = item
    trip_ids = list(trip_ids)
    st = job.settings
    blk, powers = sizing_block(job.net, block_id, trip_ids, st)
    bseed = block_seed(job.seed, b_index)
    block_table, tables = trip_tables(job.spec, blk, job.n, job.sampler, bseed)
    pack = block_pack(blk, job.spec, job.params, block_table)
    per_block, per_trip = factor_scopes(job.spec, blk)
    n = job.n
    variant = np.arange(n) % st.variants
    chunk = round_chunk(-(-n // st.variants))
    soc = np.full(n, st.depot_soc)
    t = job.net.trips.set_index("trip_id")
    blocks = job.net.blocks.set_index("trip_id")
    recs, broken = [], None
    for k, tid in enumerate(trip_ids):
        rec = pd.DataFrame({"sample": np.arange(n), "variant": variant, "soc_start": soc})
        tm0 = time.perf_counter()
        if broken is None:
            try:
                cycles = [schedule_mission(job.net, tid, job.style, mission_seed(job.seed, job.trip_index[tid], v),
                                           job.schedule, params=job.params) for v in range(st.variants)]
            except (MissionFactorError, NetworkError) as e:
                broken = f"no_mission: trip {tid}: {str(e).splitlines()[0]}"
        tm1 = time.perf_counter()
        if broken is None:
            res = evaluate_trip(job.spec, tables[k], cycles, variant, job.params, job.config,
                                {"battery.initial_soc": soc}, chunk)
            rec["status"] = res["status"].to_numpy()
            for name, col in (("energy_kwh", "net_battery_energy_kwh"), ("energy_per_km_kwh", "energy_per_km_kwh"),
                              ("distance_km", "distance_km"), ("duration_s", "duration_s"), ("soc_end", "final_soc"),
                              ("soc_min", "min_soc"), ("min_voltage_v", "min_voltage_v"),
                              ("peak_power_kw", "peak_power_kw")):
                rec[name] = res[col].to_numpy(dtype=np.float64)
            rec["behind_schedule_s"] = np.asarray([c.meta["behind_schedule_s"][-1] for c in cycles])[variant]
        else:
            rec["status"] = "no_mission"
            for name in TRIP_COLUMNS[2:]:
                rec[name] = np.nan
            rec["behind_schedule_s"] = np.nan
        rec["mission_s"], rec["engine_s"] = tm1 - tm0, time.perf_counter() - tm1   # wall time of this trip's parts
        soc_next = rec["soc_end"].to_numpy(dtype=np.float64)
        if k < len(trip_ids) - 1:
            dur = blk.layover_s[k]
            lay = layover(np.nan_to_num(soc_next, nan=0.0), dur, powers[k] * 1e3, st.layover_aux_kw * 1e3, pack,
                          soc_max=blk.soc_max)
            ok_soc = np.isfinite(soc_next)
            rec["layover_s"] = dur
            rec["layover_charger_kw"] = powers[k]
            rec["layover_soc_end"] = np.where(ok_soc, lay.soc, np.nan)
            rec["layover_charged_kwh"] = np.where(ok_soc, lay.charged_kwh, np.nan)
            rec["layover_max_current_a"] = np.where(ok_soc, lay.max_current_a, np.nan)
            soc_next = rec["layover_soc_end"].to_numpy()
        else:
            for c in ("layover_s", "layover_charger_kw", "layover_soc_end", "layover_charged_kwh",
                      "layover_max_current_a"):
                rec[c] = np.nan
        for f in per_trip:
            rec[f"factor.{f}"] = tables[k][f].to_numpy()
        for f in per_block:
            rec[f"factor.{f}"] = block_table[f].to_numpy()
        rec.insert(0, "trip_id", tid)
        rec.insert(0, "position", k)
        rec.insert(0, "block_id", str(block_id))
        rec["deadhead_m"] = float(blocks.at[tid, "deadhead_m"]) if tid in blocks.index else 0.0
        recs.append(rec)
        soc = soc_next
    out = pd.concat(recs, ignore_index=True)
    for c, vals in pack.columns().items():
        out[c] = np.tile(vals, len(trip_ids))
    nominal_v = float(np.asarray(job.params.battery.cell_nominal_voltage_v))
    out["capacity_kwh"] = np.tile(pack.capacity_c / 3600.0 * pack.cells_series * nominal_v / 1e3, len(trip_ids))
    return out


def with_battery_kwh(params, kwh: float):
    """``params`` with the pack scaled to ``kwh`` nominal (more or fewer cells in parallel: capacity, current
    limits and resistance scale together, as for a pack of more or fewer strings)."""
    from ..params import replace_path

    b = params.battery
    nominal = float(np.asarray(b.cells_series) * np.asarray(b.cells_parallel) * np.asarray(b.cell_capacity_ah)
                    * np.asarray(b.cell_nominal_voltage_v) / 1000.0)
    if not (kwh > 0 and math.isfinite(kwh)):
        raise NetworkError(f"--battery-kwh {kwh!r}: expected a pack energy > 0 kWh")
    return replace_path(params, "battery.cells_parallel", float(np.asarray(b.cells_parallel)) * kwh / nominal)


def run_network(net: Network, spec, *, n: int = 256, sampler: str = "sobol", seed: int = 0, out_dir,
                params, config=None, settings: NetworkSettings | None = None, schedule=None,
                block_ids: list[str] | None = None, overwrite: bool = False, progress: bool = True, log=None,
                workers: int | None = None, scheduler: str | None = None) -> Path:
    """Run every block of ``net`` (or ``block_ids``) ``n`` times into ``out_dir`` (see the module docstring)."""
    from ..model import SimConfig
    from ..params import as_params
    from ..runs.store import run_folder

    params = as_params(params)
    config = config or SimConfig()
    with run_folder(out_dir, log) as (out, log):
        return _run_locked(net, spec, n=n, sampler=sampler, seed=seed, out=out, params=params, config=config,
                           settings=settings or NetworkSettings(), schedule=schedule, block_ids=block_ids,
                           overwrite=overwrite, progress=progress, workers=workers, scheduler=scheduler, log=log)


def _run_locked(net, spec, *, n, sampler, seed, out: Path, params, config, settings: NetworkSettings, schedule,
                block_ids, overwrite, progress, workers, scheduler, log) -> Path:
    from ..runs import engine
    from ..runs.distributed import open_runner
    from ..params import to_flat_dict
    from ..runs.results import model_fingerprint, versions, write_json
    from ..runs.store import ChunkStore, begin_run, progress_bar, settings_hash
    from .missions import SCHEDULE_VERSION, ScheduleFactors

    t0 = time.perf_counter()
    if settings.variants < 1:
        raise NetworkError(f"variants = {settings.variants!r}: expected >= 1 mission a trip")
    stops = set(net.stop_times["stop_id"])
    for sid, kw in settings.chargers:
        if str(sid) not in stops:
            raise NetworkError(f"--charger {sid}={kw:g}: stop {sid!r} is not a stop of the network")
        if not (kw > 0 and math.isfinite(kw)):
            raise NetworkError(f"--charger {sid}={kw!r}: expected a power > 0 kW")
    all_blocks = net.block_trips()
    if block_ids is not None:
        missing = [b for b in block_ids if b not in all_blocks]
        if missing:
            raise NetworkError(f"block {missing[0]!r} is not in the network ({len(all_blocks)} blocks)")
        chosen = {b: all_blocks[b] for b in block_ids}
    else:
        chosen = all_blocks
    pspec, style, dropped = network_spec(spec)
    if dropped:
        log(f"spec '{spec.name}': mission factors {', '.join(dropped)} are not used (the timetable gives the "
            "stops, dwells and running times); its [mission] table sets the driving style")
    sch = schedule or ScheduleFactors()
    if "speed_limit_kmh" in dict(spec.mission_base):
        sch = dataclasses.replace(sch, max_speed_kmh=float(dict(spec.mission_base)["speed_limit_kmh"]))
    order = list(all_blocks)
    items = [(order.index(b), b, tuple(ids)) for b, ids in chosen.items()]
    trip_index = {tid: i for i, tid in enumerate(net.trips["trip_id"])}
    run_settings = {
        "kind": "network", "model_sha256": model_fingerprint(),
        "network": {k: v for k, v in net.meta.items() if k != "folder"},
        "network_tables_sha256": settings_hash({k: pd.util.hash_pandas_object(getattr(net, k), index=False).sum()
                                        for k in ("trips", "stop_times", "elevation", "blocks")}),
        "spec": spec.to_dict(), "sampler": sampler, "seed": int(seed), "n": int(n),
        "params": to_flat_dict(params), "settings": dataclasses.asdict(settings), "schedule": sch.to_dict(),
        "style": dataclasses.asdict(style), "schedule_version": SCHEDULE_VERSION, "blocks": [b for _, b, _ in items],
        "config": {"dt": config.dt, "integrator": config.integrator, "trace_dt": config.trace_dt},
    }
    # one chunk a block, all n samples of it: the chunk size is n
    start = begin_run(out, what="network sweep", differs="network, spec, seed, n, parameters or settings",
                      chunk_size=n, plan_chunk=lambda c: int(n), settings_for=lambda c: {**run_settings, "chunk_size": c},
                      index_dirs=lambda d: [d / "blocks"], overwrite=overwrite, log=log)
    run_settings = start.settings
    store = ChunkStore(start.chunks_dir / "blocks", start.key, log=log)
    todo = [it for it in items if not store.verified(it[0], rows=n * len(it[2]))]
    n_trips = sum(len(ids) for _, _, ids in items)
    done_trips = n_trips - sum(len(ids) for _, _, ids in todo)
    job = _Job(net, pspec, style, sch, params, config, n, sampler, seed, settings, trip_index)
    t_run = time.perf_counter()
    buckets = sorted({bucket_of(float(net.trip(t)["end_s"] - net.trip(t)["start_s"])) for _, _, ids in todo
                      for t in ids})
    with progress_bar(progress, n_trips * n, done_trips * n, label="network sweep") as advance, \
            open_runner(workers, scheduler, log=log) as runner:
        for it, rec in runner.map(_run_block, todo, job):
            store.write(it[0], rec)
            advance(n * len(it[2]))
    t_ran = time.perf_counter()
    trips = pd.concat([store.read(i) for i, _, _ in items], ignore_index=True)
    ran = trips[trips["block_id"].isin({b for _, b, _ in todo})].groupby(["block_id", "trip_id"])
    part_s = {"missions_s": float(ran["mission_s"].first().sum()), "engine_s": float(ran["engine_s"].first().sum())}
    info = net.trips.set_index("trip_id")
    for c in ("route_id", "route_short_name", "direction_id"):
        trips[c] = info.loc[trips["trip_id"], c].to_numpy()
    trips = trips[["block_id", "position", "trip_id", "route_id", "route_short_name", "direction_id", "sample",
                   "variant", *TRIP_COLUMNS, "behind_schedule_s", "layover_s", "layover_charger_kw",
                   "layover_soc_end", "layover_charged_kwh", "deadhead_m"]
                  + [c for c in trips.columns if c.startswith("factor.")]
                  + [c for c in trips.columns if c.startswith("pack_") or c in ("capacity_kwh",
                                                                               "layover_max_current_a")]]
    trips.to_parquet(out / "trips.parquet", index=False)
    from .summary import summarize

    blocks_df, summary = summarize(net, trips, settings, [b for _, b, _ in items], params, seed=seed)
    blocks_df.to_parquet(out / "blocks.parquet", index=False)
    summary["settings"] = {"n": n, "sampler": sampler, "seed": seed, "spec": spec.name,
                           "network_settings": dataclasses.asdict(settings), "schedule": sch.to_dict(),
                           "mission_factors_not_used": dropped}
    write_json(out / "network_summary.json", summary)
    write_json(out / "manifest.json", {"tool": "ebus-mc", **run_settings, "network_folder": net.meta.get("folder"),
                                       "versions": versions(),
                                       "machine": {"platform": platform.platform(), "devices": engine.n_devices()},
                                       "status_rules": {**engine.STATUS_RULES,
                                                        "no_mission": "the trip's schedule mission could not be made"}})
    t1 = time.perf_counter()
    write_json(out / "timings.json", {
        "total_s": t1 - t0, "run_s": t_ran - t_run, "summary_s": t1 - t_ran, "blocks_run": len(todo),
        "blocks_resumed": len(items) - len(todo), "trips": n_trips, "n": n, "buckets_s": buckets, **part_s,
        "trip_samples_per_s": ((n_trips - done_trips) * n / (t_ran - t_run)) if todo else None})
    return out
