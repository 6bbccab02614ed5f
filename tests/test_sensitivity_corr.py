"""Rank correlation and SRC from a synthetic sweep folder with known linear dependence; output files; CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ebus_mc.cli import app
from ebus_mc.sensitivity import (SensitivityError, correlation_ranking, oat_tornado, results_to_dict, run_methods,
                                 save_results, sobol_indices, sweep_factor_columns)
from ebus_mc.sensitivity.plots import morris_scatter, ranking_bars, sobol_bars, tornado

COEF = {"mass_factor": 3.0, "rolling_factor": -2.0, "aux_factor": 0.25}
SD = {"mass_factor": 1.0, "rolling_factor": 0.5, "aux_factor": 2.0}
NOISE_SD = 0.5
N = 4000


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """samples.parquet as a sweep writes it: sample, factor columns, outputs, status (some failed)."""
    rng = np.random.default_rng(7)
    df = pd.DataFrame({"sample": np.arange(N)})
    for name, sd in SD.items():
        df[name] = rng.normal(0.0, sd, N)
    df["cells_parallel"] = 2.0  # constant in this sweep
    lin = sum(c * df[n] for n, c in COEF.items())
    df["energy_per_km_kwh"] = 1.0 + 0.01 * (lin + rng.normal(0.0, NOISE_SD, N))
    df["peak_power_kw"] = np.exp(df["rolling_factor"])  # monotone, non-linear: rho = 1
    df["min_soc"] = 0.5 - 0.01 * df["aux_factor"] ** 3
    df["distance_km"] = 10.4
    df["status"] = "ok"
    bad = rng.choice(N, 40, replace=False)
    df.loc[bad, "status"] = "nan;tracking"
    df.loc[bad, "energy_per_km_kwh"] = 1e6 * df.loc[bad, "mass_factor"]  # garbage that must not leak in
    d = tmp_path_factory.mktemp("sweep")
    df.to_parquet(d / "samples.parquet", index=False)
    return d


def test_factor_columns_are_inferred(sweep_dir):
    df = pd.read_parquet(sweep_dir / "samples.parquet")
    assert sweep_factor_columns(df) == ["mass_factor", "rolling_factor", "aux_factor", "cells_parallel"]


def test_src_and_spearman_recover_linear_dependence(sweep_dir):
    res = correlation_ranking(sweep_dir)
    m = res.meta
    assert m["n_rows"] == N and m["n_used"] == N - 40 and m["n_failed_status"] == 40
    assert any("cells_parallel" in n for n in m["notes"])
    t = res.tables["energy_per_km_kwh"].set_index("factor")
    var = {n: (COEF[n] * SD[n]) ** 2 for n in COEF}
    sd_y = np.sqrt(sum(var.values()) + NOISE_SD**2)
    for name in COEF:
        assert t.at[name, "src"] == pytest.approx(COEF[name] * SD[name] / sd_y, abs=0.02)
    assert t["r2"].iloc[0] == pytest.approx(sum(var.values()) / sd_y**2, abs=0.01)
    assert list(res.tables["energy_per_km_kwh"]["factor"]) == ["mass_factor", "rolling_factor", "aux_factor"]
    assert np.sign(t.at["rolling_factor", "spearman"]) == -1
    pk = res.tables["peak_power_kw"].set_index("factor")
    assert pk.at["rolling_factor", "spearman"] == pytest.approx(1.0, abs=1e-12)
    assert res.tables["min_soc"]["factor"].iloc[0] == "aux_factor"
    assert res.tables["min_soc"]["value"].iloc[0] == pytest.approx(-1.0, abs=1e-12)


def test_corr_errors(tmp_path, sweep_dir):
    with pytest.raises(SensitivityError, match="samples.parquet"):
        correlation_ranking(tmp_path)
    with pytest.raises(SensitivityError, match="no column for output"):
        correlation_ranking(sweep_dir, outputs=["final_soc"])


class Lin:
    factor_names = ["a", "b"]

    def ppf(self, u):
        return pd.DataFrame(np.asarray(u, float) * [1.0, 3.0], columns=self.factor_names)


def lin_eval(table):
    y = 2.0 * table["a"] - table["b"]
    return pd.DataFrame({"energy_per_km_kwh": y, "peak_power_kw": y**2, "min_soc": 1.0 - 0.1 * y, "status": "ok"})


def test_save_results_writes_every_file_and_json_shape(tmp_path, sweep_dir):
    results = run_methods(["sobol", "morris", "oat", "corr"], problem=Lin(), evaluate=lin_eval, sweep=sweep_dir,
                          n=64, trajectories=10)
    out = save_results(results, tmp_path / "sens")
    for method in results:
        for output in ("energy_per_km_kwh", "peak_power_kw", "min_soc"):
            for ext in ("csv", "parquet", "png"):
                f = out / method / f"{output}.{ext}"
                assert f.is_file() and f.stat().st_size > 0, f
    for method in ("sobol", "morris", "oat"):
        assert (out / method / "evaluations.parquet").is_file()
    data = json.loads((out / "sensitivity.json").read_text())
    assert data == json.loads(json.dumps(results_to_dict(results)))
    first = data["sobol"]["energy_per_km_kwh"][0]
    assert {"factor", "value", "rank", "ST", "ST_conf", "S1", "S1_conf"} <= set(first)
    assert first["factor"] == "b" and first["rank"] == 1  # var(2a) = 1/3 < var(b) = 3/4
    meta = json.loads((out / "meta.json").read_text())
    assert meta["sobol"]["n_base"] == 64 and "compare" in meta
    assert (out / "compare.csv").is_file()


def test_plot_functions_take_and_return_axes():
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    sob = sobol_indices(Lin(), lin_eval, 32).tables["energy_per_km_kwh"]
    oat = oat_tornado(Lin(), lin_eval).tables["energy_per_km_kwh"]
    for fn, table, kw in ((sobol_bars, sob, {}), (tornado, oat, {}), (ranking_bars, oat, {"columns": ("value",)})):
        ax = Figure().subplots()
        assert fn(table, ax, **kw) is ax
    mor = pd.DataFrame({"factor": ["a", "b"], "mu_star": [1.0, 2.0], "mu_star_conf": [0.1, 0.1],
                        "sigma": [0.0, 1.0]})
    ax = Figure().subplots()
    assert morris_scatter(mor, ax) is ax
    assert tornado(oat) is not None  # creates its own Axes when none is given
    import matplotlib.pyplot as plt
    plt.close("all")


def test_cli_corr_json(tmp_path, sweep_dir):
    result = CliRunner().invoke(app, ["sensitivity", "--method", "corr", "--sweep", str(sweep_dir),
                                      "--out", str(tmp_path / "o"), "--json", "--no-plots"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert list(data) == ["corr"]
    assert set(data["corr"]) == {"energy_per_km_kwh", "peak_power_kw", "min_soc"}
    assert data["corr"]["energy_per_km_kwh"][0]["factor"] == "mass_factor"
    assert (tmp_path / "o" / "corr" / "energy_per_km_kwh.csv").is_file()


def test_cli_corr_without_sweep_is_a_clear_error(tmp_path):
    result = CliRunner().invoke(app, ["sensitivity", "--method", "corr", "--out", str(tmp_path)])
    assert result.exit_code != 0
    assert "--sweep" in result.output
