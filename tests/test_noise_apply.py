"""apply_factors: the right batched values on the right leaves, and vmap in_axes that match."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from ebus_mc import params as P
from ebus_mc.noise.apply import apply_factors, mission_cycles, parameter_values
from ebus_mc.noise.samplers import sample_unit
from ebus_mc.noise.spec import SpecError, load_spec
from ebus_mc.params import load_params


@pytest.fixture(scope="module")
def spec():
    return load_spec("paper-2018")


@pytest.fixture(scope="module")
def table(spec):
    return spec.ppf(sample_unit(spec.d, 6, "lhs", seed=3))


def leaf_items(tree):
    for section in P.SECTIONS:
        sec = getattr(tree, section)
        for f in dataclasses.fields(sec):
            yield f"{section}.{f.name}", getattr(sec, f.name)


def test_apply_factors_batches_the_varied_leaves(spec, table):
    params = P.load_params(overrides={"motor.stator_resistance_ohm": 0.06})  # relative factors follow params
    batch = apply_factors(params, table, spec)
    batched = batch.params
    targets = {f.target: f for f in spec.parameter_factors}
    for path, leaf in leaf_items(batched):
        nominal = np.asarray(P.get_path(params, path))
        if path not in targets:
            assert np.shape(leaf) == nominal.shape, path            # untouched (scalars stay scalars)
            np.testing.assert_array_equal(np.asarray(leaf), nominal)
            continue
        f = targets[path]
        x = table[f.name].to_numpy()
        expected = {"relative": float(nominal) * x, "additive": float(nominal) + x, "absolute": x}[f.mode]
        assert np.shape(leaf) == (len(table),), path
        np.testing.assert_allclose(np.asarray(leaf), expected, rtol=2e-7, err_msg=path)
    # spot checks that spell out the three modes
    np.testing.assert_allclose(batched.motor.stator_resistance_ohm, 0.06 * table["motor_resistance"], rtol=2e-7)
    np.testing.assert_allclose(batched.vehicle.mass_kg, table["payload"], rtol=2e-7)
    np.testing.assert_allclose(batched.environment.ambient_temperature_c, table["ambient_temperature"], rtol=2e-7)
    assert batch.n == len(table) and set(batch.batched_paths) == set(targets)


def test_additive_and_relative_follow_the_given_params(tmp_path):
    (tmp_path / "s.toml").write_text("""
[factors.passengers]
kind = "extensive"
target = "vehicle.mass_kg"
mode = "additive"
distribution = "uniform"
lower = 0.0
upper = 6750.0
why = "passengers on an empty bus"

[factors.drag]
kind = "tolerance"
target = "vehicle.drag_coefficient"
mode = "relative"
distribution = "uniform"
lower = 0.9
upper = 1.1
why = "test"
""")
    spec = load_spec(tmp_path / "s.toml")
    params = P.load_params(overrides={"vehicle.mass_kg": 11500.0, "vehicle.drag_coefficient": 0.7})
    table = pd.DataFrame({"passengers": [0.0, 750.0, 6750.0], "drag": [0.9, 1.0, 1.1]})
    batched, _ = apply_factors(params, table, spec)
    np.testing.assert_allclose(batched.vehicle.mass_kg, [11500.0, 12250.0, 18250.0], rtol=1e-7)
    np.testing.assert_allclose(batched.vehicle.drag_coefficient, [0.63, 0.7, 0.77], rtol=1e-6)


def test_nominal_row_reproduces_the_nominal_parameters(spec):
    params = P.load_params()
    row = pd.DataFrame([spec.nominal_row(params)])
    batched, _ = apply_factors(params, row, spec)
    for path, leaf in leaf_items(batched):
        np.testing.assert_allclose(np.reshape(np.asarray(leaf), np.shape(P.get_path(params, path))),
                                   np.asarray(P.get_path(params, path)), rtol=1e-7, err_msg=path)


def test_batch_axes_drive_vmap(spec, table):
    """The in_axes come with the batch (not guessed from shapes): 0 exactly on the varied leaves."""
    params = P.load_params()
    batched, axes = apply_factors(params, table, spec)
    varied = {f.target for f in spec.parameter_factors}
    for path, ax in leaf_items(axes):
        assert ax == (0 if path in varied else None), path

    def one(p):  # uses batched scalars, an unbatched scalar and an unbatched array leaf
        ocv = jnp.polyval(p.battery.ocv_coefficients[::-1], 1.0 - p.battery.initial_soc)
        return (p.vehicle.mass_kg * p.vehicle.rolling_resistance * p.vehicle.gravity_mps2
                + p.battery.cells_series * p.battery.cells_parallel * ocv)

    got = jax.vmap(one, in_axes=(axes,))(batched)
    want = []
    for i in range(len(table)):
        p_i = jax.tree_util.tree_map(lambda leaf, ax: leaf[i] if ax == 0 else leaf, batched, axes,
                                     is_leaf=lambda x: x is None)
        want.append(one(p_i))
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6)
    assert got.shape == (len(table),)


def test_out_of_range_values_are_refused_with_the_sample(spec, table):
    params = P.load_params()
    bad = table.copy()
    bad.index = np.arange(100, 100 + len(bad))  # a chunk of a larger sweep: index = sample numbers
    bad.loc[103, "initial_soc"] = 1.3
    with pytest.raises(SpecError, match=r"factor 'initial_soc': sample 103 gives battery.initial_soc = 1.3"):
        apply_factors(params, bad, spec)
    bad = table.copy()
    bad.loc[2, "cells_parallel"] = 1.5
    with pytest.raises(SpecError, match=r"factor 'cells_parallel': sample 2 .* not a whole number"):
        apply_factors(params, bad, spec)
    bad = table.copy()
    bad.loc[0, "rolling_resistance"] = np.nan
    with pytest.raises(SpecError, match=r"factor 'rolling_resistance': sample 0"):
        apply_factors(params, bad, spec)
    # check=False lets an absurd value through (e.g. to test the engine's NaN flagging)
    batched, _ = apply_factors(params, bad, spec, check=False)
    assert np.isnan(np.asarray(batched.vehicle.rolling_resistance)[0])


def test_missing_column_is_named(spec, table):
    with pytest.raises(ValueError, match="no column 'payload'"):
        parameter_values(P.load_params(), table.drop(columns="payload"), spec)


def test_no_mission_factors_no_cycles(spec, table):
    assert mission_cycles(table, spec, base_seed=0) is None


# --------------------------------------------------------------- mission factors

synth = pytest.importorskip("ebus_mc.cycles.synth")


@pytest.fixture(scope="module")
def mission_spec():
    return load_spec("paper-2018-missions")


def test_mission_spec_extends_the_default(spec, mission_spec):
    assert mission_spec.factor_names[:spec.d] == spec.factor_names
    fields = {f.name for f in dataclasses.fields(synth.MissionFactors)}
    assert mission_spec.has_mission and all(f.mission_field in fields for f in mission_spec.mission_factors)
    nominal = mission_spec.nominal_row()
    defaults = synth.MissionFactors()
    for f in mission_spec.mission_factors:
        expected = 1.0 if f.mode == "relative" else getattr(defaults, f.mission_field)
        assert nominal[f.name] == pytest.approx(expected), f.name


def test_mission_cycles_seeded_per_sample(mission_spec):
    table = mission_spec.ppf(sample_unit(mission_spec.d, 5, "lhs", seed=9))
    cycles = mission_cycles(table, mission_spec, base_seed=40)
    assert len(cycles) == 5
    base = synth.MissionFactors()
    for i, c in enumerate(cycles):
        kwargs = {}
        for f in mission_spec.mission_factors:
            x = table[f.name].iloc[i]
            kwargs[f.mission_field] = x * getattr(base, f.mission_field) if f.mode == "relative" else x
        want = synth.synthesize(synth.MissionFactors(**kwargs), seed=40 + i)
        np.testing.assert_array_equal(c.speed_mps, want.speed_mps)
        np.testing.assert_array_equal(c.grade, want.grade)
    # a chunk of the table (index labels = sample numbers) gets the same cycles as the whole table
    chunk = mission_cycles(table.iloc[3:5], mission_spec, base_seed=40)
    for a, b in zip(chunk, cycles[3:5]):
        np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
    # parameters are batched as for the default spec; mission columns do not touch them
    batch = apply_factors(P.load_params(), table, mission_spec)
    assert batch.n == 5 and set(batch.batched_paths) == {f.target for f in mission_spec.parameter_factors}


def test_nominal_mission_row_is_the_reference_route(mission_spec):
    factors, seed = synth.PRESETS["reference"]
    cycles = mission_cycles(pd.DataFrame([mission_spec.nominal_row()]), mission_spec, base_seed=seed)
    ref = synth.synthesize(factors, seed)
    np.testing.assert_array_equal(cycles[0].speed_mps, ref.speed_mps)
    np.testing.assert_array_equal(cycles[0].grade, ref.grade)


def test_bad_mission_sample_names_the_sample(mission_spec):
    table = pd.DataFrame([mission_spec.nominal_row()] * 3, index=[7, 8, 9])
    table.loc[8, "traffic_level"] = 1.5
    with pytest.raises(SpecError, match=r"sample 8: mission factors .*traffic_level"):
        mission_cycles(table, mission_spec, base_seed=0)


@pytest.mark.parametrize("fields, field, value", [
    ({"target": "mission.traffic_pattern", "distribution": "uniform", "lower": 0.0, "upper": 1.0},
     "target", "'mission.traffic_pattern'"),
    ({"target": "mission.target_mean_speed_kmh", "mode": "relative", "distribution": "uniform", "lower": 0.9,
      "upper": 1.1}, "mode", "'relative'"),
    ({"target": "mission.accel_mps2", "distribution": "uniform", "lower": 0.01, "upper": 1.0}, "lower", "0.01"),
    ({"target": "mission.max_grade", "distribution": "normal", "mean": 0.0, "sigma": 0.05}, "distribution",
     "'normal'"),
])
def test_bad_mission_factor(tmp_path, fields, field, value):
    lines = ["[factors.m]", 'kind = "mission"', 'why = "test"']
    lines += [f"{k} = {v!r}".replace("'", '"') for k, v in fields.items()]
    path = tmp_path / "m.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(SpecError) as info:
        load_spec(path)
    msg = str(info.value)
    assert str(path.resolve()) in msg and "factor 'm'" in msg and f"field '{field}' = {value}" in msg, msg


def test_batch_take_and_sample_follow_the_axes(spec, table):
    batch = apply_factors(P.load_params(), table, spec)
    part = batch.take(np.array([4, 1]))
    assert part.in_axes == batch.in_axes and part.n == 2
    np.testing.assert_array_equal(np.asarray(part.params.vehicle.mass_kg),
                                  np.asarray(batch.params.vehicle.mass_kg)[[4, 1]])
    one = batch.sample(4)
    for path, leaf in leaf_items(one):
        assert np.shape(leaf) == np.shape(P.get_path(P.load_params(), path)), path  # unbatched again
    assert float(one.vehicle.mass_kg) == float(np.asarray(batch.params.vehicle.mass_kg)[4])


def test_mission_only_spec_batches_the_cycles_not_the_parameters(tmp_path):
    """A spec of mission factors only: no parameter leaf gets a sample axis (nothing is faked); the engine
    vmaps over the per-sample cycles alone, and each sample drives the route it was given."""
    from ebus_mc.runs import engine
    from ebus_mc.cycles.core import Cycle

    (tmp_path / "m.toml").write_text("""
[factors.route]
kind = "mission"
target = "mission.route_length_km"
mode = "absolute"
distribution = "uniform"
lower = 0.8
upper = 1.6
why = "test: short routes"
""")
    spec = load_spec(tmp_path / "m.toml")
    table = pd.DataFrame({"sample": np.arange(2, dtype=np.int64), "route": [0.8, 1.6]})
    batch = apply_factors(P.load_params(), table, spec)
    assert batch.n is None and batch.batched_paths == ()
    dummy = Cycle("unused", np.array([0.0, 1.0]), np.zeros(2), np.array([0.0, 1.0]), np.zeros(2))
    out = engine.evaluate(spec, table, cycle=dummy, seed=3, params=load_params())
    cycles = mission_cycles(table, spec, base_seed=3)
    for i, c in enumerate(cycles):
        assert out.distance_km.iloc[i] == pytest.approx(c.distance_m / 1000.0, rel=0.02)
    assert out.distance_km.iloc[1] > 1.5 * out.distance_km.iloc[0]
