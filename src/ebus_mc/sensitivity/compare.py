"""Do the methods agree? One table of each spec factor's rank under every method.

Design-based methods (Sobol', Morris, OAT, corr) rank the spec's factors by
name; the elasticities rank parameter paths. A factor is matched to its
parameter through the spec (``spec.factor(name).target``) or an explicit
``targets`` mapping; mission factors have no parameter and no elasticity.

Why rankings may differ, by design of the measures:

* |elasticity| is per *percent* of the parameter and ignores how much the
  parameter varies: a precisely known parameter with a large elasticity
  (gear efficiency) ranks high by grad and low by Sobol'/OAT. The
  "linearised swing" column, |elasticity| x y x |ln(theta_high/theta_low)|,
  puts the spread back and is directly comparable with the OAT swing; where
  the two differ, the model is not linear over the factor's range (a mode
  threshold, saturation).
* OAT varies one factor at a time about nominal; Sobol' ST includes
  interactions and the whole joint distribution.
* corr measures association in a sweep's sample; SRC assumes linearity.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import pandas as pd

from .core import SensitivityResult
from .grad import KELVIN_OFFSET, is_temperature


def factor_targets(problem) -> dict[str, str]:
    """Spec factor -> parameter path (factors without a parameter target are left out)."""
    out = {}
    for name in getattr(problem, "factor_names", []):
        try:
            target = problem.factor(name).target
        except Exception:
            continue
        if isinstance(target, str) and not target.startswith("mission."):
            out[name] = target
    return out


def _param_value(problem, name: str, x: float, theta: float) -> float:
    """Parameter value of factor ``name`` at factor value ``x`` (spec modes relative/additive/absolute)."""
    mode = getattr(problem.factor(name), "mode", "absolute") if hasattr(problem, "factor") else "absolute"
    if mode == "relative":
        return theta * x
    if mode == "additive":
        return theta + x
    return x


def compare_rankings(results: Mapping[str, SensitivityResult], output: str = "energy_per_km_kwh", *,
                     problem=None, targets: Mapping[str, str] | None = None, top: int = 3
                     ) -> tuple[pd.DataFrame, dict]:
    """(table of ranks and values per factor, summary of the top-``top`` sets).

    Ranks are among the spec's factors (grad is re-ranked over the spec's
    targets). The summary has ``top`` ({method: [factors]}), ``common``
    (factors in every method's top set) and ``agree`` (all top sets equal).
    """
    targets = dict(targets) if targets is not None else (factor_targets(problem) if problem is not None else {})
    design = [m for m in ("sobol", "morris", "oat", "corr") if m in results and output in results[m].tables]
    names: list[str] = []
    for m in design:
        for f in results[m].tables[output]["factor"]:
            if f not in names:
                names.append(f)
    if not names and problem is not None:
        names = list(problem.factor_names)
    table = pd.DataFrame(index=pd.Index(names, name="factor"))
    for m in design:
        t = results[m].tables[output].set_index("factor")
        table[f"{m}_value"] = t["value"].reindex(names)
    if "grad" in results and output in results["grad"].tables:
        g = results["grad"].tables[output].set_index("factor")
        table["grad_parameter"] = [targets.get(f, "") for f in names]
        table["grad_value"] = [g["value"].get(targets.get(f, ""), np.nan) for f in names]
        if "oat" in results and output in results["oat"].tables and problem is not None:
            oat = results["oat"].tables[output].set_index("factor")
            swing = []
            for f in names:
                path = targets.get(f)
                if not path or path not in g.index or f not in oat.index:
                    swing.append(np.nan)
                    continue
                theta = float(g.at[path, "parameter_value"])
                lo = _param_value(problem, f, float(oat.at[f, "x_low"]), theta)
                hi = _param_value(problem, f, float(oat.at[f, "x_high"]), theta)
                if is_temperature(path):
                    lo, hi = lo + KELVIN_OFFSET, hi + KELVIN_OFFSET
                with np.errstate(divide="ignore", invalid="ignore"):
                    dln = abs(np.log(hi / lo)) if lo > 0 and hi > 0 else np.nan
                swing.append(abs(float(g.at[path, "value"])) * abs(float(g.at[path, "output_value"])) * dln)
            table["grad_linear_swing"] = swing
    rank_cols = {}
    for col in [c for c in table.columns if c.endswith("_value")] + (
            ["grad_linear_swing"] if "grad_linear_swing" in table.columns else []):
        method = col.rsplit("_value", 1)[0] if col.endswith("_value") else "grad_linear_swing"
        rank_cols[f"{method}_rank"] = table[col].abs().rank(ascending=False, method="min", na_option="keep")
    for k, v in rank_cols.items():
        table[k] = v
    tops = {}
    for k in rank_cols:
        method = k[:-len("_rank")]
        ordered = table[k].dropna().sort_values(kind="stable")
        tops[method] = list(ordered.index[:top])
    sets = [set(v) for v in tops.values() if v]
    common = sorted(set.intersection(*sets)) if sets else []
    summary = {"output": output, "top_n": top, "top": tops, "common": common,
               "agree": bool(sets) and all(s == sets[0] for s in sets)}
    return table.reset_index(), summary


__all__ = ["compare_rankings", "factor_targets"]
