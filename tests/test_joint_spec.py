"""The joint-draw factor kind: whole rows of a draws table, so correlated parameters stay correlated."""

import numpy as np
import pandas as pd
import pytest

from ebus_mc.noise import load_spec
from ebus_mc.noise.samplers import sample_unit
from ebus_mc.noise.spec import SpecError

SPEC = """
[meta]
name = "joint-test"

[factors.rolling]
kind = "tolerance"
target = "vehicle.rolling_resistance"
mode = "absolute"
distribution = "joint"
file = "draws.parquet"
column = "f_r"
group = "posterior"
why = "posterior draws"

[factors.aux]
kind = "extensive"
target = "auxiliary.constant_power_w"
mode = "absolute"
distribution = "joint"
file = "draws.parquet"
column = "p_aux"
group = "posterior"
unit = "W"
why = "posterior draws"

[factors.gear]
kind = "tolerance"
target = "vehicle.gear_efficiency"
mode = "absolute"
distribution = "joint"
file = "draws.parquet"
column = "eta"
group = "posterior"
why = "posterior draws"

[factors.mass]
kind = "extensive"
target = "vehicle.mass_kg"
mode = "relative"
distribution = "uniform"
lower = 0.9
upper = 1.1
why = "independent of the draws"
"""


def _draws(n=2000, seed=0):
    rng = np.random.default_rng(seed)
    cov = np.array([[1.0, -0.8, 0.5], [-0.8, 1.0, -0.3], [0.5, -0.3, 1.0]])
    z = rng.multivariate_normal(np.zeros(3), cov, size=n)
    return pd.DataFrame({"f_r": 0.010 + 0.001 * z[:, 0], "p_aux": 4000.0 + 400.0 * z[:, 1],
                         "eta": 0.95 + 0.01 * z[:, 2]})


def test_joint_factors_keep_the_draws_correlation(tmp_path):
    draws = _draws()
    draws.to_parquet(tmp_path / "draws.parquet")
    (tmp_path / "s.toml").write_text(SPEC)
    spec = load_spec(tmp_path / "s.toml")
    n = 8192
    table = spec.ppf(sample_unit(spec.d, n, "mc", seed=3))
    got = np.corrcoef(table[["rolling", "aux", "gear"]].to_numpy().T)
    want = np.corrcoef(draws[["f_r", "p_aux", "eta"]].to_numpy().T)
    # sampling error of a correlation coefficient with n rows: (1 - r^2) / sqrt(n); 4 of them
    tol = 4 * (1 - want ** 2) / np.sqrt(n) + 1e-12
    assert np.all(np.abs(got - want) <= tol), (got, want)
    # every sampled row is a row of the table (values come together, never mixed between rows)
    rows = set(map(tuple, draws[["f_r", "p_aux", "eta"]].to_numpy().round(12)))
    assert all(tuple(r) in rows for r in table[["rolling", "aux", "gear"]].to_numpy().round(12))
    # the independent factor stays independent of the group
    assert abs(np.corrcoef(table["mass"], table["rolling"])[0, 1]) < 4 / np.sqrt(n)
    # alone, a joint factor has its column's distribution (quantiles) and support
    f = spec.factor("aux")
    assert f.dist.support() == (draws["p_aux"].min(), draws["p_aux"].max())
    assert np.allclose(np.quantile(table["aux"], [0.1, 0.5, 0.9]), np.quantile(draws["p_aux"], [0.1, 0.5, 0.9]),
                       rtol=0.01)
    d = spec.to_dict()["factors"]["rolling"]
    assert d["distribution"] == "joint" and d["n_rows"] == 2000 and len(d["sha256"]) == 64


def test_joint_factor_errors_name_file_factor_and_field(tmp_path):
    _draws(50).to_parquet(tmp_path / "draws.parquet")
    _draws(40).to_csv(tmp_path / "other.csv", index=False)
    (tmp_path / "s.toml").write_text(SPEC.replace('column = "eta"', 'column = "nope"'))
    with pytest.raises(SpecError, match=r"s.toml: factor 'gear': field 'column' = 'nope': not in draws.parquet"):
        load_spec(tmp_path / "s.toml")
    (tmp_path / "s.toml").write_text(SPEC.replace('file = "draws.parquet"\ncolumn = "eta"',
                                                  'file = "other.csv"\ncolumn = "eta"'))
    with pytest.raises(SpecError, match=r"factor 'gear': field 'group' = 'posterior'.*one group draws rows of one"):
        load_spec(tmp_path / "s.toml")
    bad = _draws(50)
    bad.loc[7, "eta"] = 1.5  # a gear efficiency above 1 in row 8
    bad.to_parquet(tmp_path / "draws.parquet")
    (tmp_path / "s.toml").write_text(SPEC)
    with pytest.raises(SpecError, match=r"factor 'gear'"):
        load_spec(tmp_path / "s.toml")


@pytest.mark.parametrize("name", ["paper-2018", "paper-2018-missions", "ztbus-zurich"])
def test_specs_without_joint_factors_sample_as_before(name):
    """Bit for bit: a spec without joint factors maps u column by column through each factor's own ppf."""
    spec = load_spec(name)
    u = sample_unit(spec.d, 256, "sobol", seed=5)
    table = spec.ppf(u)
    for j, f in enumerate(spec.factors):
        np.testing.assert_array_equal(table[f.name].to_numpy(), np.asarray(f.dist.ppf(u[:, j]), np.float64))
    assert "joint" not in str(spec.to_dict())
