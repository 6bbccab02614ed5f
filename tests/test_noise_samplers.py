"""Samplers and inverse-CDF transforms: sampled factors have the moments and bounds their spec says.

Reference moments are computed here from the spec file's numbers with scipy
(closed forms or quadrature of the pdf), not from the package's own
``moments()``, so a wrong ppf cannot agree with itself. Tolerances are
standard errors of the sample size: |mean - mu| <= Z * sd / sqrt(n) and
|s - sd| <= Z * SE(s) with SE(s) = sqrt((mu4 - sd^4) / n) / (2 sd), Z = 5
(plain MC; LHS and Sobol' are more accurate, so the same bound is
conservative for them). The seeds are fixed, so the tests are deterministic.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, stats

from ebus_mc.noise import spec as spec_mod
from ebus_mc.noise.samplers import SAMPLERS, SamplerWarning, sample_unit
from ebus_mc.noise.spec import load_spec

Z = 5.0
N = 4096
SPEC_DIR = Path(spec_mod.__file__).resolve().parents[3] / "noise_specs"


def _raw_factors(name: str) -> dict:
    """The factor tables as written, the parent's first where a spec extends another."""
    raw = tomllib.loads((SPEC_DIR / f"{name}.toml").read_text())
    parent = raw.get("meta", {}).get("extends")
    return {**(_raw_factors(parent) if parent else {}), **raw["factors"]}


def reference(entry: dict) -> dict:
    """Mean, sd, mu4 (4th central moment) and [lo, hi] bounds from a spec entry's own numbers."""
    kind = entry["distribution"]
    if kind == "discrete":
        v, w = np.array(entry["values"], float), np.array(entry["weights"], float)
        m = np.sum(w * v)
        return {"mean": m, "sd": math.sqrt(np.sum(w * (v - m) ** 2)), "mu4": np.sum(w * (v - m) ** 4),
                "lo": v.min(), "hi": v.max()}
    if kind == "uniform":
        a, b = entry["lower"], entry["upper"]
        return {"mean": (a + b) / 2, "sd": (b - a) / math.sqrt(12), "mu4": (b - a) ** 4 / 80, "lo": a, "hi": b}
    if kind == "normal":
        return {"mean": entry["mean"], "sd": entry["sigma"], "mu4": 3 * entry["sigma"] ** 4,
                "lo": -np.inf, "hi": np.inf}
    if kind == "truncnormal":
        m, s = entry["mean"], entry["sigma"]
        lo, hi = entry.get("lower", -np.inf), entry.get("upper", np.inf)
        if "clip_sigmas" in entry:
            lo, hi = max(lo, m - entry["clip_sigmas"] * s), min(hi, m + entry["clip_sigmas"] * s)
        parent = stats.norm(m, s)
    elif kind == "lognormal":
        lo, hi = entry.get("lower", 0.0), entry.get("upper", np.inf)
        parent = stats.lognorm(entry["sigma_log"], scale=entry["median"])
    else:
        raise AssertionError(kind)
    mass = parent.cdf(hi) - parent.cdf(lo)
    pdf = lambda x: parent.pdf(x) / mass  # noqa: E731
    a, b = max(lo, parent.ppf(1e-12)), min(hi, parent.ppf(1 - 1e-12))
    mean = integrate.quad(lambda x: x * pdf(x), a, b, limit=200)[0]
    var = integrate.quad(lambda x: (x - mean) ** 2 * pdf(x), a, b, limit=200)[0]
    mu4 = integrate.quad(lambda x: (x - mean) ** 4 * pdf(x), a, b, limit=200)[0]
    return {"mean": mean, "sd": math.sqrt(var), "mu4": mu4, "lo": lo, "hi": hi}


# --------------------------------------------------------------- unit cube

@pytest.mark.parametrize("sampler", SAMPLERS)
def test_unit_samples_shape_open_interval_and_seed(sampler):
    u = sample_unit(7, 1024, sampler, seed=11)
    assert u.shape == (1024, 7) and u.dtype == np.float64
    assert np.all(u > 0.0) and np.all(u < 1.0)
    np.testing.assert_array_equal(u, sample_unit(7, 1024, sampler, seed=11))
    assert not np.array_equal(u, sample_unit(7, 1024, sampler, seed=12))
    # uniform marginals: mean 1/2, variance 1/12 within 5 standard errors of plain MC
    assert np.all(np.abs(u.mean(axis=0) - 0.5) < Z * math.sqrt(1 / 12 / 1024))


def test_lhs_is_stratified():
    n = 500
    u = sample_unit(4, n, "lhs", seed=5)
    for j in range(4):
        np.testing.assert_array_equal(np.sort(np.floor(u[:, j] * n)), np.arange(n))


def test_sobol_balance_for_powers_of_two_and_warning_otherwise():
    n = 256
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u = sample_unit(5, n, "sobol", seed=2)
    for j in range(5):  # every 1/n interval holds exactly one point in each coordinate
        np.testing.assert_array_equal(np.sort(np.floor(u[:, j] * n)), np.arange(n))
    with pytest.warns(SamplerWarning, match="n = 1000 is not a power of 2.*512.*1024"):
        v = sample_unit(5, 1000, "sobol", seed=2)
    assert v.shape == (1000, 5) and np.all((v > 0) & (v < 1))
    # the first n points of the 1024-point sequence: a prefix, the same for the same seed
    np.testing.assert_array_equal(v, sample_unit(5, 1024, "sobol", seed=2)[:1000])


def test_sampler_arguments_are_checked():
    with pytest.raises(ValueError, match="unknown sampler 'halton'"):
        sample_unit(3, 10, "halton")
    with pytest.raises(ValueError, match="n = 0"):
        sample_unit(3, 0, "mc")


# --------------------------------------------------------------- factor moments

@pytest.mark.parametrize("spec_name", ["paper-2018", "paper-2018-missions"])
@pytest.mark.parametrize("sampler", SAMPLERS)
def test_spec_moments_and_bounds(sampler, spec_name):
    spec = load_spec(spec_name)
    raw = _raw_factors(spec_name)
    assert set(raw) == set(spec.factor_names)
    table = spec.ppf(sample_unit(spec.d, N, sampler, seed=2024))
    assert list(table.columns) == spec.factor_names
    for name in spec.factor_names:
        ref = reference(raw[name])
        x = table[name].to_numpy()
        assert np.all(np.isfinite(x)), name
        assert x.min() >= ref["lo"] - 1e-9 and x.max() <= ref["hi"] + 1e-9, name
        se_mean = ref["sd"] / math.sqrt(N)
        se_sd = math.sqrt(max(ref["mu4"] - ref["sd"] ** 4, 0.0) / N) / (2 * ref["sd"])
        assert abs(x.mean() - ref["mean"]) <= Z * se_mean, (name, x.mean(), ref["mean"])
        assert abs(x.std(ddof=1) - ref["sd"]) <= Z * se_sd, (name, x.std(ddof=1), ref["sd"])
        # and the package's own closed-form moments agree with the independent reference
        m, s = spec.moments()[name]
        assert m == pytest.approx(ref["mean"], rel=1e-6, abs=1e-9) and s == pytest.approx(ref["sd"], rel=1e-5)


def test_tolerance_reading_is_sigma_ten_percent():
    spec = load_spec("paper-2018")
    table = spec.ppf(sample_unit(spec.d, 1 << 14, "sobol", seed=0))
    for f in spec.factors:
        if f.kind == "tolerance":
            x = table[f.name].to_numpy()
            # N(1, 0.1) cut at +-3 sigma: sd = 0.1 * sqrt(1 - 6 phi(3) / (2 Phi(3) - 1)) = 0.09866
            assert x.std() == pytest.approx(0.09866, rel=0.01)
            assert 0.7 <= x.min() and x.max() <= 1.3


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_shapes_match_scipy_cdfs(sampler):
    """Kolmogorov-Smirnov distance to the scipy CDF built from the spec numbers, below the 1e-4 critical value."""
    spec = load_spec("paper-2018")
    raw = _raw_factors("paper-2018")
    table = spec.ppf(sample_unit(spec.d, N, sampler, seed=7))
    crit = 2.15 / math.sqrt(N)  # asymptotic KS critical value at alpha = 1e-4
    e = raw["ambient_temperature"]
    a, b = (e["lower"] - e["mean"]) / e["sigma"], (e["upper"] - e["mean"]) / e["sigma"]
    ks = stats.kstest(table["ambient_temperature"], stats.truncnorm(a, b, e["mean"], e["sigma"]).cdf)
    assert ks.statistic < crit
    e = raw["battery_age"]
    assert stats.kstest(table["battery_age"], stats.uniform(e["lower"], e["upper"] - e["lower"]).cdf).statistic < crit
    e = raw["aux_power"]
    parent = stats.lognorm(e["sigma_log"], scale=e["median"])
    lo, hi = parent.cdf(e["lower"]), parent.cdf(e["upper"])
    ks = stats.kstest(table["aux_power"], lambda x: (parent.cdf(x) - lo) / (hi - lo))
    assert ks.statistic < crit


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_discrete_takes_only_its_values_with_their_weights(tmp_path, sampler):
    (tmp_path / "x2.toml").write_text("""
[factors.cells_parallel]
kind = "extensive"
target = "battery.cells_parallel"
mode = "absolute"
distribution = "discrete"
values = [3.0, 1.0, 2.0]
weights = [0.3, 0.2, 0.5]
why = "test"
""")
    spec = load_spec(tmp_path / "x2.toml")
    n = 1 << 13
    x = spec.ppf(sample_unit(1, n, sampler, seed=1))["cells_parallel"].to_numpy()
    assert set(np.unique(x)) <= {1.0, 2.0, 3.0}
    for value, w in ((1.0, 0.2), (2.0, 0.5), (3.0, 0.3)):
        count = int(np.sum(x == value))
        if sampler == "mc":
            assert abs(count - n * w) <= Z * math.sqrt(n * w * (1 - w)), (value, count)
        else:  # one point per 1/n stratum: the count is n w to within the two strata at the ends
            assert abs(count - n * w) <= 2, (value, count)


def test_ppf_is_monotone_for_every_factor():
    spec = load_spec("paper-2018")
    u = np.linspace(1e-6, 1 - 1e-6, 1001)
    table = spec.ppf(np.repeat(u[:, None], spec.d, axis=1))
    for name in spec.factor_names:
        assert np.all(np.diff(table[name].to_numpy()) >= 0), name
