"""Sensitivity plots. Each takes a ranking table (one method, one output) and an optional Axes, returns the Axes.

The tables are those of ``ebus_mc.sensitivity`` (``SensitivityResult.tables[output]``):
rank order, ``factor`` and ``value`` first, then method columns.

- :func:`tornado` (OAT): bars from the nominal output to the output with the
  factor at its low and high quantile, widest on top.
- :func:`sobol_bars` (Sobol'): S1 and ST side by side with their confidence intervals.
- :func:`morris_scatter` (Morris): mu* against sigma, labelled, with the
  sigma/mu* = 0.1, 0.5, 1 guide lines (below 0.1: almost linear; above 1:
  strongly non-linear or interacting).
- :func:`ranking_bars` (grad, corr): signed horizontal bars of one or more columns.

``save_plot(result, output, path)`` draws the method's plot on a new figure
and writes a PNG (no pyplot state is touched, safe in the CLI).
"""

from __future__ import annotations

# Lazy imports: start-up time: matplotlib loads only when something is drawn

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from .._axes import axes_or_new


_FIGSIZE = (7, 4.5)  # inches: a new figure when no Axes is given


def _head(table: pd.DataFrame, top: int | None) -> pd.DataFrame:
    return table if top is None else table.head(top)


def tornado(table: pd.DataFrame, ax=None, *, top: int | None = 15, output: str = "", title: str | None = None):
    """OAT tornado: for each factor, bars from ``nominal`` to ``low`` and to ``high``."""
    ax = axes_or_new(ax, figsize=_FIGSIZE)
    t = _head(table, top).iloc[::-1]
    y = np.arange(len(t))
    nominal = float(t["nominal"].iloc[0]) if len(t) else 0.0
    low, high = t["low"].to_numpy(float), t["high"].to_numpy(float)
    # low and high side by side in each row, so both show even when they move the output the same way
    ax.barh(y + 0.2, low - nominal, 0.4, left=nominal, color="tab:blue", label="factor at low quantile")
    ax.barh(y - 0.2, high - nominal, 0.4, left=nominal, color="tab:red", label="factor at high quantile")
    ax.axvline(nominal, color="k", lw=0.8)
    ax.set_yticks(y, t["factor"])
    ax.set_xlabel(output or "output")
    ax.legend(loc="lower right", fontsize="small")
    ax.set_title(title if title is not None else f"One-at-a-time swings{f': {output}' if output else ''}")
    return ax


def sobol_bars(table: pd.DataFrame, ax=None, *, top: int | None = 15, output: str = "", title: str | None = None):
    """Grouped bars of S1 and ST with their confidence half-widths as error bars."""
    ax = axes_or_new(ax, figsize=_FIGSIZE)
    t = _head(table, top)
    x = np.arange(len(t))
    w = 0.38
    ax.bar(x - w / 2, t["S1"], w, yerr=t["S1_conf"], capsize=3, label="first order S1", color="tab:blue")
    ax.bar(x + w / 2, t["ST"], w, yerr=t["ST_conf"], capsize=3, label="total order ST", color="tab:orange")
    ax.set_xticks(x, t["factor"], rotation=45, ha="right")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("share of output variance")
    ax.legend(fontsize="small")
    ax.set_title(title if title is not None else f"Sobol' indices{f': {output}' if output else ''}")
    return ax


def morris_scatter(table: pd.DataFrame, ax=None, *, output: str = "", title: str | None = None,
                   label_top: int | None = 10):
    """mu* (x) against sigma (y), each point labelled, with sigma/mu* guide lines."""
    ax = axes_or_new(ax, figsize=_FIGSIZE)
    mu, sigma = table["mu_star"].to_numpy(float), table["sigma"].to_numpy(float)
    ax.errorbar(mu, sigma, xerr=table["mu_star_conf"].to_numpy(float), fmt="o", ms=5, capsize=2,
                label="mu* with its confidence interval")
    conf = table["mu_star_conf"].to_numpy(float)
    lim = float(np.nanmax(np.r_[mu + np.nan_to_num(conf), sigma, 1e-12])) * 1.1
    xs = np.array([0.0, lim])
    for ratio, style in ((0.1, ":"), (0.5, "--"), (1.0, "-")):
        ax.plot(xs, ratio * xs, style, color="grey", lw=0.8, label=f"sigma/mu* = {ratio}")
    for i, name in enumerate(table["factor"]):
        if label_top is None or i < label_top:
            ax.annotate(name, (mu[i], sigma[i]), textcoords="offset points", xytext=(4, 3), fontsize="x-small")
    ax.set_xlim(0, lim)
    ax.set_ylim(0, lim)
    ax.set_xlabel("mu* (mean |elementary effect|, per unit quantile)")
    ax.set_ylabel("sigma (spread of the effects)")
    ax.legend(fontsize="x-small", loc="upper left")
    ax.set_title(title if title is not None else f"Morris screening{f': {output}' if output else ''}")
    return ax


def ranking_bars(table: pd.DataFrame, ax=None, *, columns: Sequence[str] = ("value",), top: int | None = 20,
                 output: str = "", xlabel: str | None = None, title: str | None = None):
    """Signed horizontal bars of ``columns`` (e.g. elasticity; spearman and src), first rank on top."""
    ax = axes_or_new(ax, figsize=_FIGSIZE)
    t = _head(table, top).iloc[::-1]
    y = np.arange(len(t))
    h = 0.8 / len(columns)
    for k, col in enumerate(columns):
        ax.barh(y + (k - (len(columns) - 1) / 2) * h, t[col].to_numpy(float), h, label=col)
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set_yticks(y, t["factor"], fontsize="small")
    ax.set_xlabel(xlabel or ", ".join(columns))
    if len(columns) > 1:
        ax.legend(fontsize="small")
    ax.set_title(title if title is not None else output)
    return ax


def plot_result(result, output: str, ax=None):
    """The method's plot for one output of a ``SensitivityResult``."""
    table = result.tables[output]
    m = result.method
    if m == "oat":
        return tornado(table, ax, output=output)
    if m == "sobol":
        return sobol_bars(table, ax, output=output)
    if m == "morris":
        return morris_scatter(table, ax, output=output)
    if m == "grad":
        return ranking_bars(table, ax, columns=("value",), output=output,
                            xlabel="elasticity d ln(output) / d ln(parameter)",
                            title=f"Local elasticities at nominal: {output}")
    if m == "corr":
        return ranking_bars(table, ax, columns=("spearman", "src"), output=output,
                            xlabel="Spearman rho / standardised regression coefficient",
                            title=f"Rank correlation and SRC: {output}")
    raise ValueError(f"no plot for method {m!r}")


def save_plot(result, output: str, path: str | Path, dpi: int = 120) -> Path:
    """Draw :func:`plot_result` on a fresh (non-pyplot) figure and write it as PNG."""
    from matplotlib.figure import Figure

    n = len(result.tables[output])
    height = 4.5 if result.method in ("sobol", "morris") else max(3.0, 0.28 * min(n, 20) + 1.5)
    fig = Figure(figsize=(8, height))
    ax = fig.subplots()
    plot_result(result, output, ax)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


__all__ = ["tornado", "sobol_bars", "morris_scatter", "ranking_bars", "plot_result", "save_plot"]
