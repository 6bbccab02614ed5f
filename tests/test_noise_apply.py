"""apply_factors: the right batched values on the right leaves, and vmap in_axes that match."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from ebus_mc import params as P
from ebus_mc.noise.apply import apply_factors, batch_axes, batch_size, mission_cycles, parameter_values
from ebus_mc.noise.samplers import sample_unit
from ebus_mc.noise.spec import SpecError, load_spec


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
    batched = apply_factors(params, table, spec)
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
    np.testing.assert_allclose(batched.vehicle.mass_kg, 12400.0 + table["payload"], rtol=2e-7)
    np.testing.assert_allclose(batched.environment.ambient_temperature_c, table["ambient_temperature"], rtol=2e-7)
    assert batch_size(batched) == len(table) and batch_size(params) is None


def test_nominal_row_reproduces_the_nominal_parameters(spec):
    params = P.load_params()
    row = pd.DataFrame([spec.nominal_row(params)])
    batched = apply_factors(params, row, spec)
    for path, leaf in leaf_items(batched):
        np.testing.assert_allclose(np.reshape(np.asarray(leaf), np.shape(P.get_path(params, path))),
                                   np.asarray(P.get_path(params, path)), rtol=1e-7, err_msg=path)


def test_batch_axes_drive_vmap(spec, table):
    params = P.load_params()
    batched = apply_factors(params, table, spec)
    axes = batch_axes(batched)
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
    batched = apply_factors(params, bad, spec, check=False)
    assert np.isnan(np.asarray(batched.vehicle.rolling_resistance)[0])


def test_missing_column_is_named(spec, table):
    with pytest.raises(ValueError, match="no column 'payload'"):
        parameter_values(P.load_params(), table.drop(columns="payload"), spec)


def test_no_mission_factors_no_cycles(spec, table):
    assert mission_cycles(table, spec, base_seed=0) is None
