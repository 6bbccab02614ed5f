"""Plot functions: data in, the same (or a new) Axes out, something drawn, documented columns only."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from ebus_mc.report import plots  # noqa: E402
from test_report import synthetic_traces  # noqa: E402  (one synthetic-trace generator for both files)

TRACE_COLUMNS = ["time_s", "speed_kmh", "speed_cmd_kmh", "position_m", "elevation_m", "battery_power_kw",
                 "battery_current_a", "battery_voltage_v", "soc", "motor_torque_nm", "motor_speed_rpm",
                 "aux_power_kw"]


def _traces(duration_s=400.0, scale=1.0):
    return synthetic_traces(duration_s, scale)


TR = _traces()
CASES = {"best": _traces(380, 0.6), "worst": _traces(420, 1.6)}
QUANT = {"p05": _traces(400, 0.8), "p50": _traces(400, 1.0), "p95": _traces(410, 1.3)}
VALUES = np.random.default_rng(0).normal(0.8, 0.1, 300)

CALLS = [
    (plots.speed_tracking, (TR,)), (plots.battery_voltage, (TR,)), (plots.battery_current, (TR,)),
    (plots.battery_soc, (TR,)), (plots.aux_power, (TR,)), (plots.battery_power, (TR,)),
    (plots.speed_profiles, (CASES,)), (plots.elevation_profiles, (CASES,)),
    (plots.consumption_bars, ({"nominal": 0.71, "best": 0.3, "worst": 1.2},)),
    (plots.power_comparison, (CASES,)), (plots.energy_histogram, (VALUES,)), (plots.energy_cdf, (VALUES,)),
    (plots.soc_envelope, (QUANT,)), (plots.power_envelope, (QUANT,)), (plots.convergence, (VALUES,)),
    (plots.peak_power_histogram, (VALUES * 200,)),
]


@pytest.mark.parametrize("fn,args", CALLS, ids=[c[0].__name__ for c in CALLS])
def test_plot_draws_on_the_given_axes_and_returns_it(fn, args):
    fig, ax = plt.subplots()
    try:
        assert fn(*args, ax=ax) is ax
        assert ax.lines or ax.patches or ax.collections, f"{fn.__name__} drew nothing"
    finally:
        plt.close(fig)


@pytest.mark.parametrize("fn,args", CALLS[:3], ids=[c[0].__name__ for c in CALLS[:3]])
def test_plot_makes_its_own_axes_when_none_given(fn, args):
    ax = fn(*args)
    try:
        assert isinstance(ax, matplotlib.axes.Axes)
    finally:
        plt.close(ax.figure)


def test_battery_power_window_limits_the_x_range():
    fig, ax = plt.subplots()
    plots.battery_power(TR, ax, window=(100.0, 300.0))
    x = ax.lines[0].get_xdata()
    assert x.min() >= 100.0 and x.max() <= 300.0
    assert ax.get_xlim() == (100.0, 300.0)
    plt.close(fig)


def test_quantile_lines_sit_at_the_sample_quantiles():
    fig, ax = plt.subplots()
    plots.energy_histogram(VALUES, ax)
    xs = sorted(float(line.get_xdata()[0]) for line in ax.lines)
    assert xs == pytest.approx(sorted(np.quantile(VALUES, [0.05, 0.5, 0.95])))
    plt.close(fig)


def test_consumption_bars_show_the_paper_values_beside_ours():
    fig, ax = plt.subplots()
    plots.consumption_bars({"nominal": 0.71, "best": 0.3, "worst": 1.2}, ax)
    heights = sorted(round(p.get_height(), 4) for p in ax.patches if np.isfinite(p.get_height()))
    for v in (0.7009, 0.7002, 0.19, 1.34, 0.71, 0.3, 1.2):
        assert v in heights
    plt.close(fig)


def test_running_statistics_end_at_the_full_sample_values():
    run = plots.running_statistic(VALUES, "mean")
    assert run["n"].iloc[-1] == VALUES.size
    assert run["value"].iloc[-1] == pytest.approx(VALUES.mean())
    half = (run["hi"] - run["lo"]).iloc[-1] / 2
    assert half == pytest.approx(1.96 * VALUES.std(ddof=1) / np.sqrt(VALUES.size))
    p95 = plots.running_statistic(VALUES, "p95")
    assert p95["value"].iloc[-1] == pytest.approx(np.quantile(VALUES, 0.95))
    with pytest.raises(ValueError, match="statistic"):
        plots.running_statistic(VALUES, "median")


def test_envelope_band_spans_the_traces_on_a_common_grid():
    fig, ax = plt.subplots()
    plots.power_envelope(QUANT, ax)
    band = ax.collections[0].get_paths()[0].vertices
    all_p = np.concatenate([t["battery_power_kw"].to_numpy() for t in QUANT.values()])
    assert band[:, 1].min() == pytest.approx(all_p.min(), abs=1e-9)
    assert band[:, 1].max() == pytest.approx(all_p.max(), abs=1e-9)
    plt.close(fig)


def test_missing_trace_column_is_named():
    with pytest.raises(KeyError, match="battery_voltage_v"):
        plots.battery_voltage(TR.drop(columns="battery_voltage_v"))
