"""Sweeps on a Dask cluster and sweep folders that survive faults: identical files, killed workers,
damaged chunks, a second run on a locked folder."""

from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading

import pandas as pd
import pytest

from ebus_mc.cycles.core import Cycle
from ebus_mc.cycles.io import load_cycle
from ebus_mc.noise.spec import load_spec
from ebus_mc.params import load_params
from ebus_mc.runs.store import LOCK_NAME
from ebus_mc.runs.sweep import SweepError, sweep

N, CHUNK = 128, 32  # four chunks


@pytest.fixture(scope="module")
def cycle():
    """The first 60 s of the reference cycle: a start, a stop, a hill (seconds to run)."""
    ref = load_cycle("reference")
    keep = ref.time_s <= 60.0
    return Cycle("ref60", ref.time_s[keep], ref.speed_mps[keep], ref.grade_distance_m, ref.grade,
                 aux_power_w=ref.aux_power_w[keep], source="first 60 s of reference", synthesized=True)


@pytest.fixture(scope="module")
def spec():
    return load_spec("paper-2018")


def _run(spec, cycle, out, **kw):
    kw.setdefault("progress", False)
    kw.setdefault("params", load_params())
    return sweep(spec, cycle, n=N, sampler="sobol", seed=4, out_dir=out, chunk_size=CHUNK, traces=False, **kw)


def _files(folder):
    return {name: (folder / name).read_bytes() for name in ("samples.parquet", "summary.json", "manifest.json")}


@pytest.fixture(scope="module")
def local_run(spec, cycle, tmp_path_factory):
    """The reference: the same sweep on local threads."""
    return _files(_run(spec, cycle, tmp_path_factory.mktemp("local") / "sweep"))


# --------------------------------------------------------------------------- damaged folders (no Dask)

def test_truncated_and_flipped_chunks_are_recomputed(spec, cycle, local_run, tmp_path):
    out = _run(spec, cycle, tmp_path / "s")
    chunks = out / "chunks"
    first, second = chunks / "chunk_00000000.parquet", chunks / "chunk_00000032.parquet"
    first.write_bytes(first.read_bytes()[: first.stat().st_size // 2])    # truncated (a full disk, a kill)
    data = bytearray(second.read_bytes())
    data[len(data) // 2] ^= 0xFF                                          # one flipped byte (bit rot)
    second.write_bytes(bytes(data))
    notes, ran = [], []
    _run(spec, cycle, out, log=notes.append, on_chunk=lambda s, k: ran.append(s))
    assert sorted(ran) == [0, 32]  # exactly the two damaged chunks ran again
    assert len(notes) == 2 and all("\n" not in m for m in notes)
    assert "chunk_00000000.parquet" in notes[0] and "truncated" in notes[0]
    assert "chunk_00000032.parquet" in notes[1] and "checksum mismatch" in notes[1]
    assert _files(out) == local_run


def test_chunk_without_recorded_checksum_is_recomputed(spec, cycle, local_run, tmp_path):
    """A run stopped between writing a chunk and recording its checksum: the chunk is not trusted."""
    out = _run(spec, cycle, tmp_path / "s")
    index = json.loads((out / "chunks" / "index.json").read_text())
    del index["chunks"]["chunk_00000064.parquet"]
    (out / "chunks" / "index.json").write_text(json.dumps(index))
    notes, ran = [], []
    _run(spec, cycle, out, log=notes.append, on_chunk=lambda s, k: ran.append(s))
    assert ran == [64] and len(notes) == 1 and "no checksum recorded" in notes[0]
    assert _files(out) == local_run


def test_damaged_settings_are_rewritten_or_the_folder_refused(spec, cycle, local_run, tmp_path):
    out = _run(spec, cycle, tmp_path / "s")
    settings = out / "chunks" / "settings.json"
    settings.write_text(settings.read_text()[:50])  # cut mid-file
    notes, ran = [], []
    _run(spec, cycle, out, log=notes.append, on_chunk=lambda s, k: ran.append(s))
    assert ran == []  # the chunks' index names this sweep's settings: they are reused
    assert len(notes) == 2 and "damaged" in notes[0] and "rewritten" in notes[1]
    assert _files(out) == local_run
    # damaged settings and chunks of another sweep (seed 5): refused, with the reason, nothing changed
    settings.write_text("{not json")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(SweepError, match="damaged and the chunks .* other settings") as info:
        sweep(spec, cycle, n=N, sampler="sobol", seed=5, out_dir=out, chunk_size=CHUNK, traces=False,
              progress=False, log=notes.append, params=load_params())
    assert "\n" not in str(info.value)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_second_run_on_a_locked_folder_refuses_and_changes_nothing(spec, cycle, local_run, tmp_path):
    out = tmp_path / "s"
    inside, release = threading.Event(), threading.Event()

    def hold(start, size):  # the first run pauses after its first chunk, holding the folder
        inside.set()
        release.wait(60)

    errors = []
    first = threading.Thread(target=lambda: _safe(errors, _run, spec, cycle, out, on_chunk=hold))
    first.start()
    try:
        assert inside.wait(120)
        before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.rglob("*") if p.is_file()}
        with pytest.raises(SweepError, match="another run is using this folder") as info:
            _run(spec, cycle, out)
        msg = str(info.value)
        assert "\n" not in msg and f"pid {os.getpid()}" in msg and socket.gethostname() in msg
        with pytest.raises(SweepError, match="another run is using this folder"):
            _run(spec, cycle, out, overwrite=True)  # not even --overwrite
        after = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.rglob("*") if p.is_file()}
        assert after == before
    finally:
        release.set()
        first.join(120)
    assert not errors
    assert not (out / LOCK_NAME).exists()  # released when the run ended
    assert _files(out) == local_run


def _safe(errors, fn, *args, **kw):
    try:
        fn(*args, **kw)
    except Exception as e:  # reported by the test thread
        errors.append(e)


def test_stale_lock_is_taken_over(spec, cycle, local_run, tmp_path):
    """A lock left by a process that is gone (same host) is reported and replaced."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    out = tmp_path / "s"
    out.mkdir()
    (out / LOCK_NAME).write_text(json.dumps({"pid": int(dead.stdout), "host": socket.gethostname(),
                                              "started_utc": "2020-01-01T00:00:00Z"}))
    notes = []
    _run(spec, cycle, out, log=notes.append)
    assert len(notes) == 1 and "stale lock" in notes[0]
    assert _files(out) == local_run and not (out / LOCK_NAME).exists()


# --------------------------------------------------------------------------- Dask

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    """Two one-thread worker processes, shared by the tests below (each compiles the model once)."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                  silence_logs=logging.ERROR) as c:
        yield c


def test_cluster_run_gives_identical_files_and_resumes_a_local_run(spec, cycle, local_run, cluster, tmp_path):
    """--workers 2 (a LocalCluster of two processes): the local run's files, byte for byte; and a local run
    stopped after one chunk is finished by a cluster, which runs only the missing chunks."""
    notes = []
    out = _run(spec, cycle, tmp_path / "dask", workers=2, log=notes.append)
    assert _files(out) == local_run
    assert any("LocalCluster of 2 worker processes" in m and "dashboard" in m for m in notes)
    timings = json.loads((out / "timings.json").read_text())
    assert timings["executor"] == "dask" and timings["workers"] == 2 and timings["chunks_run"] == N // CHUNK
    assert len({t["worker_pid"] for t in timings["tasks"]}) == 2  # both workers took chunks

    class Stop(Exception):
        pass

    def stop(start, size):
        raise Stop

    cut = tmp_path / "cut"
    with pytest.raises(Stop):
        _run(spec, cycle, cut, on_chunk=stop)  # a local run stopped after one chunk
    ran = []
    _run(spec, cycle, cut, scheduler=cluster.scheduler_address, on_chunk=lambda s, k: ran.append(s))
    assert sorted(ran) == [32, 64, 96]  # the cluster ran only what was missing
    assert _files(cut) == local_run


def test_killed_worker_loses_nothing(spec, cycle, local_run, cluster, tmp_path):
    """SIGKILL a worker that is running a chunk once the first chunk is in: its chunks run again elsewhere,
    every chunk is written once, the files are those of the local run."""
    client = distributed.Client(cluster)
    killed = []

    def kill_busy_worker(start, size):
        if killed:
            return
        pids = client.run(os.getpid)
        busy = [w for w, keys in client.processing().items() if keys] or list(pids)
        os.kill(pids[busy[0]], signal.SIGKILL)
        killed.append(busy[0])

    ran = []
    try:
        out = _run(spec, cycle, tmp_path / "s", scheduler=cluster.scheduler_address,
                   on_chunk=lambda s, k: (ran.append(s), kill_busy_worker(s, k)))
    finally:
        client.close()
    assert killed
    assert sorted(ran) == [0, 32, 64, 96]  # each chunk delivered and written once
    assert _files(out) == local_run
    samples = pd.read_parquet(out / "samples.parquet")
    assert samples["sample"].tolist() == list(range(N))


def test_sensitivity_rows_on_the_cluster_match_local(spec, cycle, cluster):
    """The sensitivity evaluator cut into chunk tasks (the sweeps' 32-sample shape, compiled already) gives the
    local DataFrame, bit for bit."""
    from ebus_mc.runs.distributed import DaskRunner
    from ebus_mc.sensitivity import bus_evaluator
    from ebus_mc.runs.sweep import draw_table

    table = draw_table(spec, 64, "lhs", 2).drop(columns="sample")
    local = bus_evaluator(spec, cycle, params=load_params())(table)
    with distributed.Client(cluster) as client:
        runner = DaskRunner(client)
        from ebus_mc.runs import engine

        remote = engine.evaluate_on(runner, spec, table, cycle=cycle, chunk_size=32, params=load_params())
        assert len(runner.timings) == 2
        via_evaluator = bus_evaluator(spec, cycle, runner=runner, params=load_params())(table)
    pd.testing.assert_frame_equal(remote, engine.evaluate(spec, table, cycle=cycle,
                                  params=load_params()), check_exact=True)
    pd.testing.assert_frame_equal(via_evaluator, local, check_exact=True)


@pytest.mark.slow
def test_a_network_sweep_on_the_cluster_gives_the_local_tables(cluster, tmp_path):
    """A network sweep with deadheads, depot legs and a charger, two blocks in two tasks: on the cluster the
    local run's trips, empty legs, blocks and summary, value for value (but the wall-time columns)."""
    from network_feeds import LAT0, lon_at, write_feed

    from ebus_mc.model import SimConfig
    from ebus_mc.networks import BlockRule, import_feed
    from ebus_mc.networks.sweep import NetworkSettings, run_network

    # two buses, each T1 -> T2 -> T3 the same way (back empty between), from and to a depot 1 km west
    times = [[("08:00:00", "08:00:00"), ("08:02:00", "08:02:30"), ("08:04:40", "08:04:40")],
             [("08:19:40", "08:19:40"), ("08:21:40", "08:22:10"), ("08:24:20", "08:24:20")],
             [("08:39:40", "08:39:40"), ("08:41:40", "08:42:10"), ("08:44:20", "08:44:20")]]
    trips = [(f"{bus}{k + 1}", 0, t) for bus in "TU" for k, t in enumerate(times)]
    net = import_feed(write_feed(tmp_path / "f", trips=trips), date="20240102",
                      block_rule=BlockRule(max_deadhead_m=2000.0))
    kw = dict(n=8, config=SimConfig(dt=0.1), schedule={"running_time_cv": 0.0, "signal_stops_per_km": 0.0},
              settings=NetworkSettings(variants=2, depot=(LAT0, lon_at(-1000.0)), chargers=(("P2", 150.0),)),
              progress=False, params=load_params(), group_size=1)
    local = run_network(net, load_spec("paper-2018"), out_dir=tmp_path / "local", **kw)
    notes = []
    remote = run_network(net, load_spec("paper-2018"), out_dir=tmp_path / "dask", scheduler=cluster.scheduler_address,
                         log=notes.append, **kw)
    assert any(m.startswith("dask") for m in notes), notes
    wall = ["mission_s", "engine_s", "call_fill"]
    for name in ("trips.parquet", "deadheads.parquet", "blocks.parquet"):
        a, b = (pd.read_parquet(d / name) for d in (local, remote))
        assert len(a) > 0 and list(a.columns) == list(b.columns), name
        pd.testing.assert_frame_equal(a.drop(columns=[c for c in wall if c in a]),
                                      b.drop(columns=[c for c in wall if c in b]), check_exact=True)
    legs = pd.read_parquet(local / "deadheads.parquet")
    assert sorted(set(legs["leg"])) == ["deadhead", "pull_in", "pull_out"] and legs["block_id"].nunique() == 2
    sa, sb = (json.loads((d / "network_summary.json").read_text()) for d in (local, remote))
    assert sa["blocks"] == sb["blocks"] and sa["routes"] == sb["routes"]


def test_bad_executor_options_are_refused(spec, cycle, tmp_path):
    from ebus_mc.runs.distributed import DistributedError, open_runner

    with pytest.raises(DistributedError, match="not both"):
        with open_runner(workers=2, scheduler="tcp://127.0.0.1:1"):
            pass
    with pytest.raises(DistributedError, match=">= 1"):
        with open_runner(workers=0):
            pass


def test_cli_refuses_a_locked_folder_in_one_line(tmp_path):
    """`ebus-mc sweep` on a folder another live run holds: exit code 2, one line on stderr, nothing changed."""
    from typer.testing import CliRunner

    from ebus_mc.cli import app

    out = tmp_path / "s"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / LOCK_NAME).write_text(json.dumps({"pid": holder.pid, "host": socket.gethostname(),
                                                  "started_utc": "2026-01-01T00:00:00Z"}))
        before = {p: p.read_bytes() for p in out.rglob("*")}
        res = CliRunner().invoke(app, ["sweep", "-n", "8", "--out", str(out), "--no-progress"])
    finally:
        holder.kill()
        holder.wait()
    assert res.exit_code == 2
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "another run is using this folder" in lines[0]
    assert f"pid {holder.pid}" in lines[0]
    assert {p: p.read_bytes() for p in out.rglob("*")} == before
