"""One-at-a-time tornado: each factor at its low and high quantile, the others nominal.

``2 d + 1`` runs in one batched ``evaluate`` call: the nominal row, then for
each factor the row with that factor at ``q_low`` and the row at ``q_high``.
Rows come from the problem's ``nominal_row(params)`` and
``quantile_row(name, q, params)`` (a noise Spec has both); a problem without
them uses the median (``ppf(0.5)``) as nominal.

Reading it: ``swing = |y(high) - y(low)|`` is how far the output moves when
one factor goes across its central 90 % (default) range; it ignores
interactions and the joint spread (compare with Sobol' ST). The ranking
``value`` is the ``range`` of the three outputs (low, nominal, high), which
equals the swing whenever the output is monotone in the factor and, unlike
the swing, does not vanish for a factor that acts both ways: ambient
temperature raises the auxiliary power both below the heating and above the
cooling comfort point, so p5 and p95 may give similar energies while both
differ from nominal. The nominal point counts only where it lies inside the
factor's [low, high] band; a nominal outside it (a spec whose distribution
sits away from the nominal bus, e.g. an aged battery against a new nominal
one) would add the offset, not the uncertainty, so there the range is the
swing. A factor whose low and high quantiles coincide (a narrow discrete
one) has range 0.

Failed runs: a factor whose low or high run failed gets ``value`` NaN (ranked
last) and the reason in ``status_low`` / ``status_high``; a failed nominal run
raises, as nothing can be measured against it.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import pandas as pd

from .core import (DEFAULT_OUTPUTS, Evaluator, SensitivityError, SensitivityResult, evaluations_frame,
                   factor_names, failure_meta, rank_table, run_evaluator)


def _number(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return np.nan


def _row_from_ppf(problem, names, q: dict[str, float]) -> dict[str, Any]:
    u = np.full((1, len(names)), 0.5)
    for name, level in q.items():
        u[0, names.index(name)] = level
    table = problem.ppf(u)
    if not isinstance(table, pd.DataFrame):
        table = pd.DataFrame(np.asarray(table), columns=names)
    return {n: table[n].iloc[0] for n in names}


def oat_rows(problem, q_low: float = 0.05, q_high: float = 0.95, params=None) -> pd.DataFrame:
    """The 2d+1 factor rows: nominal, then (low, high) for each factor in order.

    Has a ``case`` column (``nominal`` / ``low`` / ``high``) and ``varied``
    (the factor moved, or empty) beside the factor columns.
    """
    if not 0.0 < q_low < q_high < 1.0:
        raise SensitivityError(f"OAT: need 0 < q_low < q_high < 1, got q_low={q_low}, q_high={q_high}")
    names = factor_names(problem)
    has_rows = hasattr(problem, "nominal_row") and hasattr(problem, "quantile_row")
    if has_rows:
        nominal = dict(problem.nominal_row(params))
    else:
        nominal = _row_from_ppf(problem, names, {})
    rows = [{**{n: nominal[n] for n in names}, "case": "nominal", "varied": ""}]
    for name in names:
        for case, q in (("low", q_low), ("high", q_high)):
            row = dict(problem.quantile_row(name, q, params)) if has_rows else _row_from_ppf(problem, names, {name: q})
            rows.append({**{n: row[n] for n in names}, "case": case, "varied": name})
    return pd.DataFrame(rows)


def oat_tornado(problem, evaluate: Evaluator, *, q_low: float = 0.05, q_high: float = 0.95, params=None,
                outputs: Sequence[str] = DEFAULT_OUTPUTS, accept: Sequence[str] = ()) -> SensitivityResult:
    """OAT swings for each output, ranked by range (see the module docstring).

    Table columns: ``value`` (= range = max - min of low, high and, where it
    lies inside the factor's band, nominal),
    ``swing`` (= |high - low|), ``low``/``high`` (output with the
    factor at q_low/q_high), ``nominal`` (output at nominal), ``delta_low``,
    ``delta_high`` (change from nominal), ``x_low``/``x_high``/``x_nominal``
    (the factor's values), ``status_low``/``status_high``.
    """
    names = factor_names(problem)
    rows = oat_rows(problem, q_low, q_high, params)
    table = rows[names].reset_index(drop=True)
    res, ok = run_evaluator(evaluate, table, outputs, accept=accept)
    if not ok[0]:
        raise SensitivityError(f"OAT: the nominal run failed (status {res['status'].iloc[0]!r}); "
                               f"nothing to measure the swings against")
    status = res["status"].astype(str).to_numpy()
    lo_idx = 1 + 2 * np.arange(len(names))
    hi_idx = lo_idx + 1
    x_lo = np.array([_number(rows[n].iloc[i]) for n, i in zip(names, lo_idx)])
    x_hi = np.array([_number(rows[n].iloc[i]) for n, i in zip(names, hi_idx)])
    x_nom = np.array([_number(rows[n].iloc[0]) for n in names])
    with np.errstate(invalid="ignore"):
        inside = (np.fmin(x_lo, x_hi) <= x_nom) & (x_nom <= np.fmax(x_lo, x_hi))
    tables = {}
    for out in outputs:
        y = res[out].to_numpy(dtype=float)
        y = np.where(ok, y, np.nan)
        low, high, nom = y[lo_idx], y[hi_idx], y[0]
        mid = np.where(inside, nom, low)  # nominal outside the band: the range is the swing
        t = pd.DataFrame({
            "factor": names, "range": np.fmax(np.fmax(low, high), mid) - np.fmin(np.fmin(low, high), mid),
            "swing": np.abs(high - low), "low": low, "high": high, "nominal": nom,
            "delta_low": low - nom, "delta_high": high - nom,
            "x_low": [rows[n].iloc[i] for n, i in zip(names, lo_idx)],
            "x_high": [rows[n].iloc[i] for n, i in zip(names, hi_idx)],
            "x_nominal": [rows[n].iloc[0] for n in names], "nominal_inside": inside,
            "status_low": status[lo_idx], "status_high": status[hi_idx],
        })
        # a failed low or high run leaves the factor unmeasured: NaN, not the range of what is left
        t.loc[~(ok[lo_idx] & ok[hi_idx]), "range"] = np.nan
        tables[out] = rank_table(t, key="range", by_abs=False)
    fmeta = failure_meta(names, None, res, ok, accept)
    n_failed = fmeta["n_failed_runs"]
    meta = {"method": "oat", "q_low": q_low, "q_high": q_high, "n_runs": int(len(table)), **fmeta,
            "nominal_from": "problem.nominal_row/quantile_row" if hasattr(problem, "quantile_row")
            else "median (ppf(0.5)): the problem has no nominal_row",
            "columns": {"range": "max - min of the output over low, nominal (where inside the factor's band) and "
                                 "high: the ranking value",
                        "swing": "|high - low|: equals the range when the output is monotone in the factor"},
            "notes": [f"{n_failed} OAT run(s) failed; their factors have value NaN"] if n_failed else []}
    evals = pd.concat([rows[["case", "varied"]].reset_index(drop=True),
                       evaluations_frame(names, None, table, res, outputs)], axis=1)
    return SensitivityResult("oat", tables, meta, evals)


__all__ = ["oat_tornado", "oat_rows"]
