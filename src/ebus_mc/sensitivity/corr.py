"""Rank correlations and standardised regression coefficients from an existing sweep (no new runs).

Reads ``samples.parquet`` of a sweep folder (``sample``, factor columns,
outputs, ``status``; docs/INTERFACES.md) and keeps only rows with status
``"ok"`` and finite values.

Reading them: Spearman's rho is the correlation of the ranks: +1/-1 for a
monotone dependence, whatever its shape. The standardised regression
coefficient SRC_i = b_i sd(x_i) / sd(y) of a linear least-squares fit says how
many output standard deviations one factor standard deviation moves the
output; for independent factors and a nearly linear model SRC_i^2 is factor
i's share of the variance (compare Sobol' S1) and sum SRC_i^2 = R^2. ``r2``
(in ``meta`` and every row) tells how far to trust the SRCs: well below 1,
the model is not linear in the factors and the SRCs miss part of the story.
Both measure association in the sample: correlated factors share credit.
"""

from __future__ import annotations

# Lazy imports: start-up time: ranking a finished sweep folder does not load JAX (the model's output names)

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from ..noise.spec import RESERVED_NAMES
from .core import DEFAULT_OUTPUTS, SensitivityError, SensitivityResult, rank_table, status_ok


def _model_outputs() -> set[str]:
    try:
        from ..model import SCALAR_OUTPUTS
        return set(SCALAR_OUTPUTS)
    except Exception:  # model not importable: the list of docs/INTERFACES.md
        return {"energy_per_km_kwh", "distance_km", "duration_s", "battery_energy_out_kwh", "regen_energy_kwh",
                "net_battery_energy_kwh", "aux_energy_kwh", "loss_rolling_kwh", "loss_aero_kwh",
                "grade_energy_kwh", "loss_copper_kwh", "loss_inverter_kwh", "loss_gear_kwh", "loss_battery_kwh",
                "loss_brake_kwh", "peak_power_kw", "peak_regen_power_kw", "min_soc", "final_soc",
                "min_voltage_v", "speed_rmse_kmh", "energy_balance_residual"}


def load_sweep_samples(sweep: str | Path) -> pd.DataFrame:
    """``samples.parquet`` of a sweep folder (or the file itself)."""
    path = Path(sweep)
    if path.is_dir():
        path = path / "samples.parquet"
    if not path.is_file():
        raise SensitivityError(f"{path}: no such file (corr needs a sweep folder with samples.parquet)")
    return pd.read_parquet(path)


def sweep_factor_columns(samples: pd.DataFrame, outputs: Sequence[str] = ()) -> list[str]:
    """Numeric columns that are neither outputs nor bookkeeping: the factors."""
    skip = RESERVED_NAMES | _model_outputs() | set(outputs)
    return [c for c in samples.columns if c not in skip and pd.api.types.is_numeric_dtype(samples[c])
            and not pd.api.types.is_bool_dtype(samples[c])]


def correlation_ranking(sweep: str | Path | pd.DataFrame, *, outputs: Sequence[str] = DEFAULT_OUTPUTS,
                        factors: Sequence[str] | None = None, accept: Sequence[str] = ()) -> SensitivityResult:
    """Spearman rho (ranked by |rho|) and SRC of each factor, per output.

    ``sweep`` is a sweep folder, its ``samples.parquet`` or the samples
    DataFrame. Table columns: ``value`` (= spearman), ``spearman``,
    ``spearman_p``, ``src``, ``r2`` (of the linear fit of that output).
    Rows count when their status is ``ok`` (or only ``accept``-ed reasons)
    and their values are finite.
    """
    samples = sweep if isinstance(sweep, pd.DataFrame) else load_sweep_samples(sweep)
    missing = [o for o in outputs if o not in samples.columns]
    if missing:
        raise SensitivityError(f"corr: the sweep has no column for output(s) {missing}")
    factors = list(factors) if factors is not None else sweep_factor_columns(samples, outputs)
    absent = [f for f in factors if f not in samples.columns]
    if absent:
        raise SensitivityError(f"corr: the sweep has no column for factor(s) {absent}")
    n_total = len(samples)
    ok = np.ones(n_total, bool)
    if "status" in samples.columns:
        ok &= status_ok(samples["status"], accept)
    n_status_failed = int((~ok).sum())
    values = samples[list(factors) + list(outputs)].to_numpy(dtype=float)
    ok &= np.all(np.isfinite(values), axis=1)
    data = samples.loc[ok]
    notes = []
    constant = [f for f in factors if data[f].nunique() <= 1]
    if constant:
        notes.append(f"constant in the sweep, left out: {constant}")
    used = [f for f in factors if f not in constant]
    if not used:
        raise SensitivityError("corr: no factor varies in the sweep")
    if len(data) < len(used) + 3:
        raise SensitivityError(f"corr: {len(data)} usable rows for {len(used)} factors; need more samples")

    x = data[used].to_numpy(dtype=float)
    zx = (x - x.mean(axis=0)) / x.std(axis=0)
    design = np.column_stack([np.ones(len(zx)), zx])
    tables, r2s = {}, {}
    for out in outputs:
        y = data[out].to_numpy(dtype=float)
        rho, pval = [], []
        for j in range(len(used)):
            if np.ptp(y) == 0:
                rho.append(np.nan)
                pval.append(np.nan)
                continue
            r = stats.spearmanr(x[:, j], y)
            rho.append(float(r.statistic))
            pval.append(float(r.pvalue))
        if np.ptp(y) == 0:
            src, r2 = np.full(len(used), np.nan), np.nan
            notes.append(f"{out} is constant in the sweep")
        else:
            zy = (y - y.mean()) / y.std()
            coef, *_ = np.linalg.lstsq(design, zy, rcond=None)
            src = coef[1:]
            resid = zy - design @ coef
            r2 = float(1.0 - resid @ resid / (zy @ zy))
        r2s[out] = r2
        rows = pd.DataFrame({"factor": used, "spearman": rho, "spearman_p": pval, "src": src, "r2": r2})
        tables[out] = rank_table(rows, key="spearman", by_abs=True)
    meta = {"method": "corr", "source": None if isinstance(sweep, pd.DataFrame) else str(sweep),
            "n_rows": n_total, "n_used": int(ok.sum()), "n_failed_status": n_status_failed, "accept": list(accept),
            "n_nonfinite": int(n_total - n_status_failed - ok.sum()), "factors": used, "r2": r2s,
            "notes": notes}
    return SensitivityResult("corr", tables, meta, None)


__all__ = ["correlation_ranking", "load_sweep_samples", "sweep_factor_columns"]
