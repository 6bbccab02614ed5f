"""Sobol', Morris and OAT recover known answers of analytic test functions.

The functions are injected as ``evaluate`` into exactly the code the bus model
runs through (unit-cube design -> problem.ppf -> table -> evaluate -> outputs),
with tiny Spec-like problems supplying ``factor_names`` and ``ppf``.

Reference values:
- Ishigami (a = 7, b = 0.1; Ishigami & Homma 1990, as in SALib's test suite):
  closed-form variances V1 = (1 + b pi^4/5)^2 / 2, V2 = a^2/8, V13 = 8 b^2 pi^8/225,
  V = V1 + V2 + V13 + ... (computed below, giving S1 = 0.314, 0.442, 0; ST = 0.558, 0.442, 0.244).
- Linear y = sum c_i x_i with independent x_i: S1_i = ST_i = c_i^2 var(x_i) / sum_j c_j^2 var(x_j);
  Morris with uniform x_i: every elementary effect is c_i (hi_i - lo_i) per unit quantile.
- Morris on Ishigami: the exact mu*, mu, sigma of the elementary-effect
  distribution of the same grid, by enumerating every grid pair (Morris 1991:
  each effect of a trajectory design is a draw from that distribution).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from ebus_mc.sensitivity import SensitivityError, morris_screening, oat_tornado, sobol_indices
from ebus_mc.sensitivity.morris import grid_margin, to_unit_levels

A, B = 7.0, 0.1


class Ishigami:
    """x_i uniform on [-pi, pi]."""

    factor_names = ["x1", "x2", "x3"]

    def ppf(self, u):
        return pd.DataFrame(-np.pi + 2.0 * np.pi * np.asarray(u, float), columns=self.factor_names)


def ishigami(x: np.ndarray) -> np.ndarray:
    return np.sin(x[:, 0]) + A * np.sin(x[:, 1]) ** 2 + B * x[:, 2] ** 4 * np.sin(x[:, 0])


def evaluate_ishigami(table: pd.DataFrame) -> pd.DataFrame:
    return pd.DataFrame({"y": ishigami(table[["x1", "x2", "x3"]].to_numpy(float)), "status": "ok"})


def ishigami_indices():
    v1 = 0.5 * (1.0 + B * np.pi**4 / 5.0) ** 2
    v2 = A**2 / 8.0
    v13 = 8.0 * B**2 * np.pi**8 / 225.0
    v = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v


class LinearNormal:
    """x_i ~ N(mean_i, sd_i), y = sum c_i x_i."""

    factor_names = ["a", "b", "c", "d"]
    mean = np.array([1.0, -2.0, 10.0, 0.0])
    sd = np.array([1.0, 0.5, 2.0, 3.0])
    coef = np.array([2.0, -3.0, 0.5, 0.0])

    def ppf(self, u):
        return pd.DataFrame(self.mean + self.sd * stats.norm.ppf(np.asarray(u, float)), columns=self.factor_names)


class LinearUniform:
    factor_names = ["a", "b", "c"]
    lo = np.array([0.0, 10.0, -1.0])
    hi = np.array([2.0, 11.0, 1.0])
    coef = np.array([1.5, -4.0, 0.25])

    def ppf(self, u):
        return pd.DataFrame(self.lo + (self.hi - self.lo) * np.asarray(u, float), columns=self.factor_names)


def linear_evaluator(coef, names):
    def evaluate(table):
        y = table[names].to_numpy(float) @ coef
        return pd.DataFrame({"y": y, "y2": 2.0 * y + 1.0})
    return evaluate


def by_factor(table: pd.DataFrame, col: str) -> pd.Series:
    return table.set_index("factor")[col]


# ---------------------------------------------------------------------------------------------
# Sobol'
# ---------------------------------------------------------------------------------------------

def test_sobol_recovers_ishigami():
    s1, st = ishigami_indices()
    assert s1 == pytest.approx([0.3139, 0.4424, 0.0], abs=1e-3)
    assert st == pytest.approx([0.5576, 0.4424, 0.2437], abs=1e-3)
    res = sobol_indices(Ishigami(), evaluate_ishigami, 2048, seed=3, outputs=["y"])
    t = res.tables["y"]
    names = Ishigami.factor_names
    got_s1, got_st = by_factor(t, "S1")[names].to_numpy(), by_factor(t, "ST")[names].to_numpy()
    assert got_s1 == pytest.approx(s1, abs=0.03)
    assert got_st == pytest.approx(st, abs=0.03)
    # the intervals are honest: the truth lies inside 2 half-widths of the 95 % interval
    assert np.all(np.abs(got_st - st) <= 2 * by_factor(t, "ST_conf")[names].to_numpy() + 1e-3)
    assert list(t["factor"]) == ["x1", "x2", "x3"]  # ranked by ST
    assert list(t["rank"]) == [1, 2, 3]
    assert res.meta["n_runs"] == 2048 * 5 and res.meta["n_blocks_dropped"] == 0
    assert res.evaluations.shape[0] == 2048 * 5 and "u.x1" in res.evaluations


def test_sobol_recovers_linear_model_and_rounds_n():
    p = LinearNormal()
    var = (p.coef * p.sd) ** 2
    expected = var / var.sum()
    res = sobol_indices(p, linear_evaluator(p.coef, p.factor_names), 1000, seed=1, outputs=["y", "y2"])
    assert res.meta["n_base"] == 1024 and any("rounded up" in n for n in res.meta["notes"])
    for out in ("y", "y2"):  # an affine change of the output leaves the indices alone
        t = res.tables[out]
        assert by_factor(t, "S1")[p.factor_names].to_numpy() == pytest.approx(expected, abs=0.03)
        assert by_factor(t, "ST")[p.factor_names].to_numpy() == pytest.approx(expected, abs=0.03)
    assert res.tables["y"]["factor"].iloc[-1] == "d"  # the factor with no effect ranks last


def test_sobol_drops_failed_blocks_and_reports_them():
    def evaluate(table):
        out = evaluate_ishigami(table)
        bad = table["x1"].to_numpy() > 0.99 * np.pi  # about 0.5 % of the runs
        out.loc[bad, "status"] = "nan"
        out.loc[bad, "y"] = np.nan
        return out

    res = sobol_indices(Ishigami(), evaluate, 2048, seed=3, outputs=["y"])
    m = res.meta
    assert m["n_failed_runs"] > 0 and m["failure_reasons"] == {"nan": m["n_failed_runs"]}
    assert 0 < m["n_blocks_dropped"] <= m["n_failed_runs"]
    assert any("dropped" in n for n in m["notes"])
    s1, st = ishigami_indices()
    t = res.tables["y"]
    assert by_factor(t, "ST")[Ishigami.factor_names].to_numpy() == pytest.approx(st, abs=0.05)
    assert np.isfinite(t["value"]).all()

    with pytest.raises(SensitivityError, match=r"run\(s\) failed.*max_failed_fraction"):
        sobol_indices(Ishigami(), evaluate, 256, seed=3, outputs=["y"], max_failed_fraction=0.0)


def test_nonfinite_output_with_ok_status_counts_as_failed():
    def evaluate(table):
        out = evaluate_ishigami(table)
        out.loc[table["x2"].to_numpy() > 0.995 * np.pi, "y"] = np.inf  # status still says "ok"
        return out

    res = sobol_indices(Ishigami(), evaluate, 512, seed=0, outputs=["y"])
    assert res.meta["failure_reasons"] == {"nonfinite_output": res.meta["n_failed_runs"]}
    assert res.meta["n_failed_runs"] > 0
    assert (res.evaluations["status"] == "nonfinite_output").sum() == res.meta["n_failed_runs"]


def test_evaluator_contract_errors():
    with pytest.raises(SensitivityError, match="no column for output"):
        sobol_indices(Ishigami(), evaluate_ishigami, 8, outputs=["energy_per_km_kwh"])
    with pytest.raises(SensitivityError, match="rows"):
        sobol_indices(Ishigami(), lambda t: evaluate_ishigami(t).iloc[:-1], 8, outputs=["y"])


# ---------------------------------------------------------------------------------------------
# Morris
# ---------------------------------------------------------------------------------------------

def exact_morris(problem, f, levels: int, margin: float | None):
    """mu*, mu, sigma of the elementary effects over every pair of the (mapped) grid."""
    names = problem.factor_names
    d = len(names)
    grid = to_unit_levels(np.linspace(0.0, 1.0, levels), levels, margin)
    jump = levels // 2  # SALib's step p / (2 (p - 1)) is p/2 grid intervals
    step = grid[jump] - grid[0]
    out = {}
    for i in range(d):
        effects = []
        others = [range(levels)] * (d - 1)
        for k in range(levels - jump):
            for combo in itertools.product(*others):
                idx = list(combo[:i]) + [k] + list(combo[i:])
                lo = grid[idx][None, :]
                hi = lo.copy()
                hi[0, i] = grid[k + jump]
                u = np.vstack([lo, hi])
                y = f(problem.ppf(u).to_numpy(float))
                effects.append((y[1] - y[0]) / step)
        e = np.array(effects)
        out[names[i]] = (np.mean(np.abs(e)), np.mean(e), np.std(e, ddof=0), np.std(np.abs(e), ddof=0))
    return out


@pytest.mark.parametrize("margin", [None, 0.125])
def test_morris_recovers_ishigami_exact_grid_statistics(margin):
    r = 600
    res = morris_screening(Ishigami(), evaluate_ishigami, r, levels=4, margin=margin, seed=2, outputs=["y"])
    exact = exact_morris(Ishigami(), ishigami, 4, margin)
    t = res.tables["y"].set_index("factor")
    for name, (mu_star, mu, sigma, sd_abs) in exact.items():
        tol = 4.0 * sd_abs / math.sqrt(r) + 1e-9  # 4 standard errors of a mean of r effects
        assert t.at[name, "mu_star"] == pytest.approx(mu_star, abs=tol), name
        assert t.at[name, "sigma"] == pytest.approx(sigma, abs=4.0 * sigma / math.sqrt(r) + 0.15 * sigma + 1e-9)
    # the ranking is the exact one; x3 acts only through its interaction with x1 (mu ~ 0, sigma ~ mu*)
    assert list(res.tables["y"]["factor"]) == sorted(exact, key=lambda n: -exact[n][0])
    assert abs(t.at["x3", "mu"]) < 0.25 * t.at["x3", "mu_star"]
    assert t.at["x3", "sigma"] > 0.5 * t.at["x3", "mu_star"]
    if margin == 0.125:  # the cell-midpoint grid steps x2 by exactly pi: sin^2 aliases to no effect
        assert exact["x2"][0] == pytest.approx(0.0, abs=1e-12) and t.at["x2", "mu_star"] < 1e-9
    else:
        assert t.at["x2", "mu_star"] > 1.0
    assert res.meta["n_runs"] == r * 4
    assert res.meta["margin"] == pytest.approx(grid_margin(4, margin))


def test_morris_recovers_linear_model_exactly():
    p = LinearUniform()
    res = morris_screening(p, linear_evaluator(p.coef, p.factor_names), 20, levels=6, seed=0, outputs=["y", "y2"])
    t = res.tables["y"].set_index("factor")
    expected = p.coef * (p.hi - p.lo)
    assert t.loc[p.factor_names, "mu_star"].to_numpy() == pytest.approx(np.abs(expected), rel=1e-9)
    assert t.loc[p.factor_names, "mu"].to_numpy() == pytest.approx(expected, rel=1e-9)
    assert t.loc[p.factor_names, "sigma"].to_numpy() == pytest.approx(0.0, abs=1e-9)
    assert list(res.tables["y"]["factor"]) == ["b", "a", "c"]  # |-4|, 3, 0.5
    t2 = res.tables["y2"].set_index("factor")
    assert t2.loc[p.factor_names, "mu_star"].to_numpy() == pytest.approx(2 * np.abs(expected), rel=1e-9)


def test_morris_drops_failed_trajectories():
    p = LinearUniform()
    base = linear_evaluator(p.coef, p.factor_names)

    def evaluate(table):
        out = base(table)
        out["status"] = np.where(table["a"].to_numpy() > 1.7, "tracking", "ok")
        return out

    res = morris_screening(p, evaluate, 60, seed=4, outputs=["y"], max_failed_fraction=0.9)
    assert res.meta["n_trajectories_dropped"] > 0
    assert res.meta["failure_reasons"] == {"tracking": res.meta["n_failed_runs"]}
    t = res.tables["y"].set_index("factor")
    assert t.loc[p.factor_names, "mu_star"].to_numpy() == pytest.approx(np.abs(p.coef * (p.hi - p.lo)), rel=1e-9)
    with pytest.raises(SensitivityError, match="trajectories"):
        morris_screening(p, evaluate, 60, seed=4, outputs=["y"])


# ---------------------------------------------------------------------------------------------
# OAT
# ---------------------------------------------------------------------------------------------

class SpecLike(LinearNormal):
    """With nominal_row / quantile_row like a noise Spec; nominal is NOT the median here."""

    nominal = {"a": 0.0, "b": 0.0, "c": 0.0, "d": 0.0}

    def nominal_row(self, params=None):
        return dict(self.nominal)

    def quantile_row(self, name, q, params=None):
        row = self.nominal_row(params)
        j = self.factor_names.index(name)
        row[name] = float(self.mean[j] + self.sd[j] * stats.norm.ppf(q))
        return row


def test_oat_linear_swings_with_spec_rows_and_one_batched_call():
    p = SpecLike()
    calls = []

    def evaluate(table):
        calls.append(len(table))
        return linear_evaluator(p.coef, p.factor_names)(table)

    res = oat_tornado(p, evaluate, q_low=0.05, q_high=0.95, outputs=["y"])
    assert calls == [2 * 4 + 1]
    t = res.tables["y"].set_index("factor")
    x_lo = p.mean + p.sd * stats.norm.ppf(0.05)
    x_hi = p.mean + p.sd * stats.norm.ppf(0.95)
    assert t.loc[p.factor_names, "value"].to_numpy() == pytest.approx(np.abs(p.coef) * (x_hi - x_lo), rel=1e-12)
    assert t.loc[p.factor_names, "swing"].to_numpy() == pytest.approx(np.abs(p.coef) * (x_hi - x_lo), rel=1e-12)
    assert t.loc[p.factor_names, "x_low"].to_numpy() == pytest.approx(x_lo)
    assert (t["nominal"] == 0.0).all()  # the spec's nominal row (all 0), not the median
    # b's and c's nominal 0 lies outside their p5-p95 band: their range is the swing, not the offset
    assert list(t.loc[p.factor_names, "nominal_inside"]) == [True, False, False, True]
    assert t.loc[p.factor_names, "delta_high"].to_numpy() == pytest.approx(p.coef * x_hi)
    assert list(res.tables["y"]["factor"]) == ["a", "b", "c", "d"]  # swings 6.6, 4.9, 3.3, 0
    assert res.tables["y"]["value"].iloc[-1] == 0.0


def test_oat_falls_back_to_median_and_flags_failures():
    p = LinearUniform()
    base = linear_evaluator(p.coef, p.factor_names)

    def evaluate(table):
        out = base(table)
        out["status"] = np.where(table["c"].to_numpy() > 0.5, "voltage_limit", "ok")
        return out

    res = oat_tornado(p, evaluate, q_low=0.1, q_high=0.9, outputs=["y"])
    t = res.tables["y"].set_index("factor")
    assert t.at["a", "value"] == pytest.approx(1.5 * 0.8 * 2.0)
    assert t.at["a", "nominal"] == pytest.approx(float((p.ppf([[0.5] * 3]).to_numpy() @ p.coef)[0]))
    assert np.isnan(t.at["c", "value"]) and t.at["c", "status_high"] == "voltage_limit"
    assert res.tables["y"]["factor"].iloc[-1] == "c"  # NaN ranks last
    assert res.meta["n_failed_runs"] == 1

    def nominal_fails(table):
        out = base(table)
        out["status"] = "nan"
        return out

    with pytest.raises(SensitivityError, match="nominal run failed"):
        oat_tornado(p, nominal_fails, outputs=["y"])


def test_oat_ranks_a_two_sided_factor_by_its_range():
    """y = x1^2 + 0.1 x2 with x symmetric about 0: x1's p5 and p95 give the same y (swing 0), range > 0."""
    p = LinearUniform()
    p.lo, p.hi = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])

    def evaluate(table):
        return pd.DataFrame({"y": table["a"] ** 2 + 0.1 * table["b"]})

    res = oat_tornado(p, evaluate, outputs=["y"])
    t = res.tables["y"].set_index("factor")
    assert t.at["a", "swing"] == pytest.approx(0.0, abs=1e-12)
    assert t.at["a", "value"] == pytest.approx(0.9**2)
    assert t.at["b", "value"] == pytest.approx(t.at["b", "swing"]) == pytest.approx(0.18)
    assert list(res.tables["y"]["factor"]) == ["a", "b", "c"]


def test_accepted_physical_flags_count_as_runs_but_nonfinite_never_does():
    """``accept`` keeps rows flagged e.g. voltage_limit when their outputs are finite, and says how many."""

    def evaluate(table):
        out = evaluate_ishigami(table)
        x1 = table["x1"].to_numpy()
        out.loc[x1 < -0.9 * np.pi, "status"] = "voltage_limit"          # 5 % of the runs, finite outputs
        nan_rows = x1 > 0.995 * np.pi
        out.loc[nan_rows, "status"] = "voltage_limit;nan"
        out.loc[nan_rows, "y"] = np.nan
        return out

    with pytest.raises(SensitivityError, match="voltage_limit"):
        sobol_indices(Ishigami(), evaluate, 512, seed=0, outputs=["y"])
    res = sobol_indices(Ishigami(), evaluate, 1024, seed=0, outputs=["y"], accept=("voltage_limit",))
    m = res.meta
    assert m["n_accepted_flagged"] > 0.03 * m["n_runs"]
    assert m["n_failed_runs"] == m["failure_reasons"]["nan"] > 0  # the NaN rows stay failed
    assert m["failed_mean_quantile"]["x1"] > 0.99  # failures sit at x1's top end
    assert abs(m["failed_mean_quantile"]["x2"] - 0.5) < 0.2
    _, st = ishigami_indices()
    assert by_factor(res.tables["y"], "ST")[Ishigami.factor_names].to_numpy() == pytest.approx(st, abs=0.05)
