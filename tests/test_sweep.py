"""The Monte Carlo engine and sweep folder: determinism, resuming, failure flagging, bias."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

from ebus_mc import model
from ebus_mc.runs import engine
from ebus_mc.cycles.core import Cycle
from ebus_mc.cycles.io import load_cycle
from ebus_mc.noise.spec import load_spec
from ebus_mc.params import load_params
from ebus_mc.runs.sweep import draw_table, sweep


@pytest.fixture(scope="module")
def short_cycle():
    """The first 240 s of the reference cycle (two stops, a hill), for fast sweeps."""
    ref = load_cycle("reference")
    keep = ref.time_s <= 240.0
    return Cycle("ref240", ref.time_s[keep], ref.speed_mps[keep], ref.grade_distance_m, ref.grade,
                 aux_power_w=ref.aux_power_w[keep], source="first 240 s of reference", synthesized=True)


@pytest.fixture(scope="module")
def spec():
    return load_spec("paper-2018")


def test_chunk_size_does_not_change_results(spec, short_cycle):
    table = draw_table(spec, 40, "lhs", 3)
    a = engine.evaluate(spec, table, cycle=short_cycle, chunk_size=8, params=load_params())
    b = engine.evaluate(spec, table, cycle=short_cycle, chunk_size=40, params=load_params())
    for k in model.SCALAR_OUTPUTS:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-6, atol=1e-9, err_msg=k)
        assert np.array_equal(a[k].to_numpy(), b[k].to_numpy(), equal_nan=True), k  # bit for bit (engine.py)
    assert (a.status == b.status).all()


DEVICE_SCRIPT = textwrap.dedent('''
    import sys, json
    import numpy as np
    from ebus_mc.runs import engine
    from ebus_mc.cycles.core import Cycle
    from ebus_mc.cycles.io import load_cycle
    from ebus_mc.noise.spec import load_spec
    from ebus_mc.params import load_params
    from ebus_mc.runs.sweep import draw_table
    import jax
    ref = load_cycle("reference"); keep = ref.time_s <= 120.0
    cyc = Cycle("ref120", ref.time_s[keep], ref.speed_mps[keep], ref.grade_distance_m, ref.grade,
                aux_power_w=ref.aux_power_w[keep])
    spec = load_spec("paper-2018")
    chunk = int(sys.argv[1])
    df = engine.evaluate(spec, draw_table(spec, 40, "lhs", 5), cycle=cyc, params=load_params(), chunk_size=chunk)
    import ebus_mc
    print(json.dumps({"devices": len(jax.devices()), "loop_kernels": ebus_mc.loop_kernels_active(),
                      "out": {k: df[k].tolist() for k in engine.model.SCALAR_OUTPUTS}}))
''')


def test_device_count_does_not_change_results():
    """1 device, 1 thread, small chunks vs 2 devices, 2 concurrent shards, one big chunk: the same numbers,
    bit for bit (every shard runs the same single-device program; engine.py's docstring says why)."""
    out = {}
    for n, chunk in ((1, 4), (2, 40)):
        env = dict(os.environ, EBUS_MC_DEVICES=str(n), EBUS_MC_THREADS=str(n))
        env.pop("XLA_FLAGS", None)
        res = subprocess.run([sys.executable, "-c", DEVICE_SCRIPT, str(chunk)], capture_output=True, text=True,
                             env=env, timeout=600)
        assert res.returncode == 0, res.stderr[-2000:]
        out[n] = json.loads(res.stdout.strip().splitlines()[-1])
        assert out[n]["devices"] == n
    for k in model.SCALAR_OUTPUTS:
        a, b = np.asarray(out[1]["out"][k]), np.asarray(out[2]["out"][k])
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=0, err_msg=k)  # what issue 4 asks
        assert np.array_equal(a, b), k  # what the engine's design gives


def test_loop_kernels_change_speed_not_results():
    """The one-kernel time-step loops (ebus_mc/__init__.py) are on by default and off with
    EBUS_MC_LOOP_KERNELS=0; both code paths give the same numbers to float32 rounding (the kernels are
    generated differently, e.g. fused multiply-adds, so not bit for bit)."""
    out = {}
    for flag in ("1", "0"):
        env = dict(os.environ, EBUS_MC_LOOP_KERNELS=flag)
        env.pop("XLA_FLAGS", None)
        res = subprocess.run([sys.executable, "-c", DEVICE_SCRIPT, "40"], capture_output=True, text=True,
                             env=env, timeout=600)
        assert res.returncode == 0, res.stderr[-2000:]
        out[flag] = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["1"]["loop_kernels"] is True and out["0"]["loop_kernels"] is False
    for k in model.SCALAR_OUTPUTS:
        a, b = np.asarray(out["1"]["out"][k]), np.asarray(out["0"]["out"][k])
        # measured on the reference cycle: at most 4.3e-7 relative (inverter loss) and 1.1e-7 absolute in the
        # energy-balance residual (itself ~1e-5, hence absolute); 1e-5 / 1e-6 are ~20x / ~10x those
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 if k == "energy_balance_residual" else 0,
                                   err_msg=k)


WARN_SCRIPT = textwrap.dedent('''
    import sys, warnings
    if sys.argv[1] == "jax-first":
        import jax  # noqa: F401
    from ebus_mc import bench, model
    from ebus_mc.cycles.io import load_cycle
    from ebus_mc.params import load_params
    cyc = bench.cycle_of_duration(load_cycle("reference"), 10.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.run(cyc, load_params())
    print(sum("not compiled as one kernel" in str(w.message) for w in caught))
''')


def test_jax_imported_first_warns_once():
    """Importing JAX before ebus_mc leaves the slow loop path on: the first run says so (once)."""
    counts = {}
    for order in ("jax-first", "ebus-mc-first"):
        env = dict(os.environ)
        env.pop("XLA_FLAGS", None)
        res = subprocess.run([sys.executable, "-c", WARN_SCRIPT, order], capture_output=True, text=True, env=env,
                             timeout=300)
        assert res.returncode == 0, res.stderr[-2000:]
        counts[order] = int(res.stdout.strip().splitlines()[-1])
    assert counts == {"jax-first": 1, "ebus-mc-first": 0}


def _read(folder):
    return {name: (folder / name).read_bytes() for name in ("samples.parquet", "summary.json", "manifest.json")}


def test_large_shards_give_the_same_numbers(spec, short_cycle, monkeypatch):
    """One thread running a 4096-sample shard vs two threads of 2048 (the default split): bit for bit.
    (A per-block reduction was compiled differently at 4096 lanes and moved auxiliary energy by 3e-7.)"""
    from ebus_mc import bench

    cyc = bench.cycle_of_duration(short_cycle, 20.0)
    table = draw_table(spec, 4096, "mc", 11)
    out = {}
    for threads in ("2", "1"):
        monkeypatch.setenv("EBUS_MC_THREADS", threads)
        out[threads] = engine.evaluate(spec, table, cycle=cyc, chunk_size=4096, params=load_params())
    for k in model.SCALAR_OUTPUTS:
        assert np.array_equal(out["1"][k].to_numpy(), out["2"][k].to_numpy(), equal_nan=True), k


def test_thread_count_setting(monkeypatch):
    """EBUS_MC_THREADS sets how many shards run at once; chunks round to whole 16-lane shards of it;
    a bad value is refused by name."""
    monkeypatch.setenv("EBUS_MC_THREADS", "3")
    assert engine.n_workers() == 3
    assert engine.round_chunk(50) == 96 and engine.round_chunk(1) == 48
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv("EBUS_MC_THREADS", bad)
        with pytest.raises(ValueError, match="EBUS_MC_THREADS"):
            engine.n_workers()
    monkeypatch.delenv("EBUS_MC_THREADS")
    assert engine.n_workers() >= 1


def test_kill_and_resume_gives_identical_files(spec, short_cycle, tmp_path):
    full = sweep(spec, short_cycle, n=80, sampler="lhs", seed=1, out_dir=tmp_path / "full", chunk_size=32,
                 progress=False, traces=False, params=load_params())

    class Killed(Exception):
        pass

    def die_after_first(start, size):
        raise Killed

    with pytest.raises(Killed):
        sweep(spec, short_cycle, n=80, sampler="lhs", seed=1, out_dir=tmp_path / "cut", chunk_size=32,
              progress=False, traces=False, on_chunk=die_after_first, params=load_params())
    chunks = sorted((tmp_path / "cut" / "chunks").glob("chunk_*.parquet"))
    assert len(chunks) == 1
    assert not (tmp_path / "cut" / "samples.parquet").exists()
    calls = []
    resumed = sweep(spec, short_cycle, n=80, sampler="lhs", seed=1, out_dir=tmp_path / "cut", chunk_size=32,
                    progress=False, traces=False, on_chunk=lambda s, k: calls.append(s), params=load_params())
    assert calls == [32, 64]  # only the missing chunks ran
    assert _read(full) == _read(resumed)
    df = pd.read_parquet(resumed / "samples.parquet")
    assert df["sample"].tolist() == list(range(80))


def test_resume_refuses_a_different_sweep(spec, short_cycle, tmp_path):
    from ebus_mc.runs.sweep import SweepError

    sweep(spec, short_cycle, n=8, seed=1, out_dir=tmp_path / "s", chunk_size=8, progress=False, traces=False,
          params=load_params())
    with pytest.raises(SweepError, match="different sweep"):
        sweep(spec, short_cycle, n=8, seed=2, out_dir=tmp_path / "s", chunk_size=8, progress=False, traces=False,
              params=load_params())


def test_nan_sample_is_flagged_and_others_unaffected(spec, short_cycle):
    table = draw_table(spec, 8, "mc", 0)
    clean = engine.evaluate(spec, table, cycle=short_cycle, chunk_size=8, params=load_params())
    bad = table.copy()
    bad.loc[3, "motor_resistance"] = np.nan  # an absurd (NaN) stator resistance for one sample
    out = engine.evaluate(spec, bad, cycle=short_cycle, chunk_size=8, check=False, params=load_params())
    assert "nan" in out.loc[3, "status"]
    others = out.index != 3
    assert (out.loc[others, "status"] == clean.loc[others, "status"]).all()
    for k in ("energy_per_km_kwh", "peak_power_kw", "min_soc"):
        np.testing.assert_allclose(out.loc[others, k], clean.loc[others, k], rtol=1e-6)
    # the summary leaves it out
    from ebus_mc.runs.results import summarize

    s = summarize(out)
    assert s["failed"] >= 1 and s["ok"] == int((out.status == "ok").sum())
    assert np.isfinite(s["outputs"]["energy_per_km_kwh"]["mean"])


def test_divergent_integrator_is_flagged(spec, short_cycle):
    """RK4 at 10 ms is unstable on the stiff current loop: every sample must be flagged, none averaged."""
    table = draw_table(spec, 4, "mc", 0)
    out = engine.evaluate(spec, table, cycle=short_cycle, config=model.SimConfig(dt=0.01, integrator="rk4"),
                          chunk_size=4, params=load_params())
    assert (out.status != "ok").all()


def test_sweep_folder_and_median_near_nominal(spec, tmp_path):
    """The default spec on the reference cycle: the sweep's median energy lies near the nominal run.

    Exact agreement is not expected: several factors act asymmetrically (heating rises below 18 C but
    cannot go negative above it; a rolling-resistance winter tail), so the median sits a few percent
    above nominal. With every factor at its own median the engine gives what the model gives with those
    parameter values set directly (several factors' medians are off nominal: battery resistance x1.25,
    which curtails regeneration through the BMS charge derating, +1.8 %; payload +0.9 %).
    """
    cyc = load_cycle("reference")
    folder = sweep(spec, cyc, n=128, sampler="sobol", seed=0, out_dir=tmp_path / "sw", progress=False,
                   params=load_params())
    nominal, _ = model.run(cyc, load_params())
    summary = json.loads((folder / "summary.json").read_text())
    e = summary["outputs"]["energy_per_km_kwh"]
    assert abs(e["p50"] / nominal["energy_per_km_kwh"] - 1.0) < 0.10
    assert e["p5"] < nominal["energy_per_km_kwh"] < e["p95"]
    for key in ("mean", "std", "p1", "p5", "p50", "p95", "p99", "mean_ci", "p95_ci"):
        assert key in e
    assert e["mean_ci"][0] <= e["mean"] <= e["mean_ci"][1]
    medians = pd.DataFrame([{f.name: float(f.ppf(np.array([0.5]))[0]) for f in spec.factors}])
    med = engine.evaluate(spec, medians, cycle=cyc, params=load_params())
    from ebus_mc.noise.apply import parameter_values
    at_medians = {k: np.asarray(v)[0].tolist() for k, v in parameter_values(load_params(), medians, spec).items()}
    direct, _ = model.run(cyc, load_params(overrides=at_medians))
    assert med.energy_per_km_kwh.iloc[0] == pytest.approx(direct["energy_per_km_kwh"], rel=1e-5)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["cycle"]["synthesized"] is True and len(manifest["cycle"]["sha256"]) == 64
    assert manifest["spec"]["name"] == "paper-2018" and manifest["sampler"] == "sobol"
    for label in ("best", "worst", "p05", "p50", "p95"):
        tr = pd.read_parquet(folder / "traces" / f"{label}.parquet")
        assert list(tr.columns[1:]) == model.TRACE_COLUMNS and len(tr) > 1000
    samples = pd.read_parquet(folder / "samples.parquet")
    assert set(spec.factor_names) <= set(samples.columns) and "status" in samples.columns
    best = pd.read_parquet(folder / "traces" / "best.parquet")["sample"].iloc[0]
    assert samples.loc[samples["sample"] == best, "energy_per_km_kwh"].iloc[0] == pytest.approx(
        samples.loc[samples.status == "ok", "energy_per_km_kwh"].min())


def test_mission_spec_runs_per_sample_cycles(short_cycle):
    spec = load_spec("paper-2018-missions")
    table = draw_table(spec, 4, "lhs", 0)
    out = engine.evaluate(spec, table, cycle=short_cycle, seed=7, chunk_size=4, params=load_params())
    assert out.distance_km.nunique() == 4  # each sample drove its own synthesized mission
    again = engine.evaluate(spec, table, cycle=short_cycle, seed=7, chunk_size=2, params=load_params())
    np.testing.assert_allclose(out.energy_per_km_kwh, again.energy_per_km_kwh, rtol=1e-6)


def test_mission_batch_inputs_are_each_cycles_own_inputs():
    """Per-sample cycles padded to one grid (cycles.core.pad_cycles) and put on the step grid give, row by
    row, exactly the inputs of each cycle alone padded by the model (standstill, inactive): padding keeps
    the samples and adds nothing the model would integrate."""
    from ebus_mc.cycles import synth

    cfg = model.SimConfig()
    cycles = synth.synthesize_batch([{"route_length_km": 1.0}, {"route_length_km": 1.6}], base_seed=5)
    n_steps = model.bucket_steps(max(c.duration_s for c in cycles), cfg)
    batch = engine.prepare_batch_inputs(cycles, cfg, n_steps=n_steps)
    for i, c in enumerate(cycles):
        alone = model.prepare_inputs(c, cfg, n_steps=n_steps)
        for name in ("speed_cmd", "accel_cmd", "aux_base_w", "active", "initial_speed"):
            assert np.array_equal(np.asarray(getattr(batch, name))[i], np.asarray(getattr(alone, name)),
                                  equal_nan=True), name
        active_steps = int(np.asarray(batch.active)[i].sum())
        assert active_steps == int(np.floor(c.duration_s / cfg.dt + 1e-9)) < n_steps
