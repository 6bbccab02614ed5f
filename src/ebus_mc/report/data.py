"""Reading a sweep folder, the nominal runs behind the paper's figures, and the report's tables.

Plain Python and pandas; the only model call is ``nominal_runs``.
"""

from __future__ import annotations

# Lazy imports: start-up time: the model (JAX) loads only when the nominal runs are drawn

import dataclasses
import json
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..cycles.core import Cycle
from ..paper import paper_values
from ._format import _fmt

#: The cycles of the paper's nominal runs: the validation route and the synthetic extremes.
NOMINAL_CYCLES = ("reference", "best", "worst")

#: Quantile-sample traces a sweep writes (docs/INTERFACES.md), in drawing order.
TRACE_NAMES = ("p05", "p50", "p95", "best", "worst")

#: The paper's cycle inputs (Tables 2 and 6 and the validation-route facts; ``data/paper_reference.toml``).
#: Keys are those of ``cycles.stats.cycle_stats`` (grades here in percent); rows of ``cycle_inputs_table``.
PAPER_CYCLE_INPUTS: dict[str, dict[str, float]] = {
    name: paper_values(f"cycle_inputs.{name}") for name in NOMINAL_CYCLES}

_CYCLE_ROWS = {  # row key -> label
    "duration_s": "duration (s)",
    "distance_km": "distance (km)",
    "mean_speed_kmh": "average speed (km/h)",
    "max_speed_kmh": "max. speed (km/h)",
    "stops": "number of stops",
    "stops_per_km": "stops per km (1/km)",
    "mean_dwell_s": "mean dwell at a stop (s)",
    "standstill_share_pct": "standstill share of time (%)",
    "max_accel_mps2": "max. acceleration (m/s2)",
    "max_decel_mps2": "max. deceleration (m/s2, magnitude)",
    "min_grade_pct": "min. road grade (%)",
    "max_grade_pct": "max. road grade (%)",
    "elevation_min_m": "min. elevation (m, from start)",
    "elevation_max_m": "max. elevation (m, from start)",
    "elevation_net_m": "net elevation change (m)",
    "total_climb_m": "total climb (m)",
}

_ENERGY = paper_values("energy_per_km_kwh")
#: The paper's kWh/km of each nominal cycle (its simulated value on the reference route).
PAPER_ENERGY_BY_CYCLE = {"reference": _ENERGY["nominal simulated"], "best": _ENERGY["best"], "worst": _ENERGY["worst"]}

#: Measured auxiliary power on the validation route (validation-route facts), kW.
PAPER_AUX_POWER_KW = paper_values("aux_power_kw")


class ReportError(ValueError):
    """A sweep or sensitivity folder cannot be read (message names the file and what is wrong)."""


# --- reading ---------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class SweepData:
    path: Path
    samples: pd.DataFrame           # sorted by ``sample``
    summary: dict[str, Any]
    manifest: dict[str, Any]
    traces: dict[str, pd.DataFrame]  # quantile name -> trace frame (those present)

    @property
    def ok(self) -> pd.DataFrame:
        """Rows with ``status == "ok"``, in sample order."""
        if "status" not in self.samples.columns:
            return self.samples
        return self.samples[self.samples["status"] == "ok"]


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ReportError(f"{path}: missing (a sweep folder holds samples.parquet, summary.json, "
                          f"manifest.json and traces/)") from None
    except json.JSONDecodeError as e:
        raise ReportError(f"{path}: not valid JSON: {e}") from None


def load_sweep(sweep_dir: str | Path) -> SweepData:
    """Read a sweep folder (docs/INTERFACES.md, "Sweep folder")."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise ReportError(f"{sweep_dir}: not a folder (expected a sweep folder)")
    sp = sweep_dir / "samples.parquet"
    try:
        samples = pd.read_parquet(sp)
    except FileNotFoundError:
        raise ReportError(f"{sp}: missing") from None
    for col in ("sample", "energy_per_km_kwh"):
        if col not in samples.columns:
            raise ReportError(f"{sp}: no column '{col}'")
    samples = samples.sort_values("sample", kind="stable").reset_index(drop=True)
    summary = _read_json(sweep_dir / "summary.json")
    manifest = _read_json(sweep_dir / "manifest.json")
    traces = {}
    for name in TRACE_NAMES:
        tp = sweep_dir / "traces" / f"{name}.parquet"
        if tp.exists():
            tr = pd.read_parquet(tp)
            missing = {"time_s", "soc", "battery_power_kw"} - set(tr.columns)
            if missing:
                raise ReportError(f"{tp}: missing trace column(s) {sorted(missing)}")
            traces[name] = tr
    return SweepData(sweep_dir, samples, summary, manifest, traces)


# --- the model runs behind the paper's figures -----------------------------------------------

def nominal_runs(params=None, config=None, cycles: Sequence[str | Cycle] = NOMINAL_CYCLES
                 ) -> dict[str, tuple[dict, pd.DataFrame]]:
    """Run the model once per cycle with traces: ``{name: (scalars, traces)}``.

    ``cycles`` are built-in names (``load_cycle``) or ``Cycle`` objects (keyed
    by ``Cycle.name``). ``params=None`` is the nominal vehicle, ``config=None`` the model's default.
    """
    from ..model import run
    from ..params import load_params

    params = load_params() if params is None else params
    out = {}
    for c in cycles:
        if isinstance(c, (str, Path)):
            from ..cycles.io import load_cycle

            cycle = load_cycle(c)
        else:
            cycle = c
        key = c if isinstance(c, str) else cycle.name
        scalars, traces = run(cycle, params, config, trace=True)
        out[key] = ({k: float(np.asarray(v)) for k, v in scalars.items()}, traces)
    return out


def load_cycles(names: Sequence[str], fallbacks: Mapping[str, str] | None = None) -> dict[str, Cycle]:
    """Built-in or file cycles by name (or by ``fallbacks[name]``, e.g. a file path); others are left out."""
    from ..cycles.io import load_cycle

    out = {}
    for name in names:
        tries = [name] + ([fallbacks[name]] if fallbacks and fallbacks.get(name) else [])
        errors = []
        for t in tries:
            try:
                out[name] = load_cycle(t)
                break
            except Exception as e:  # noqa: BLE001 - a sweep may name a cycle that is not on this machine
                errors.append(f"{t}: {e}")
        else:
            warnings.warn(f"report: cycle '{name}' not loaded for the inputs table: {'; '.join(errors)}",
                          stacklevel=2)
    return out


def cycle_inputs_table(cycles: Mapping[str, Cycle], paper: Mapping[str, Mapping[str, float]] | None = None
                       ) -> pd.DataFrame:
    """Table 6-like inputs of each cycle: one row per quantity, a column per cycle and its paper value.

    Values come from ``cycles.stats.cycle_stats`` plus the grade range and the
    total climb of the grade profile. Columns ``<name> (paper)`` hold the
    paper's Table 2 / Table 6 values where the paper gives one.
    """
    from ..cycles.stats import cycle_stats

    paper = PAPER_CYCLE_INPUTS if paper is None else paper
    cols = {}
    for name, cycle in cycles.items():
        st = {k: v for k, v in cycle_stats(cycle).items()}
        st["max_decel_mps2"] = abs(float(st.get("max_decel_mps2", np.nan)))
        g = np.asarray(cycle.grade, dtype=float)
        st["min_grade_pct"] = 100.0 * float(st.get("min_grade", g.min() if g.size else np.nan))
        st["max_grade_pct"] = 100.0 * float(st.get("max_grade", g.max() if g.size else np.nan))
        if "standstill_share" in st:
            st["standstill_share_pct"] = 100.0 * float(st["standstill_share"])
        if "total_climb_m" not in st:
            _, elev = cycle.elevation_m()
            st["total_climb_m"] = float(np.clip(np.diff(elev), 0, None).sum()) if elev.size > 1 else 0.0
        cols[name] = [float(st.get(k, np.nan)) for k in _CYCLE_ROWS]
        if name in paper:
            cols[f"{name} (paper)"] = [float(paper[name].get(k, np.nan)) for k in _CYCLE_ROWS]
    return pd.DataFrame(cols, index=pd.Index(list(_CYCLE_ROWS.values()), name="quantity"))


def summary_table(summary: Mapping[str, Any]) -> pd.DataFrame:
    """summary.json's outputs as rows: mean, std, p5, p50, p95 and the two intervals."""
    rows = []
    for name, s in summary.get("outputs", {}).items():
        mci, pci = s.get("mean_ci", [np.nan, np.nan]), s.get("p95_ci", [np.nan, np.nan])
        rows.append({"output": name, "mean": s.get("mean"), "mean 95% CI": f"{_fmt(mci[0])} - {_fmt(mci[1])}",
                     "std": s.get("std"), "p5": s.get("p5"), "p50": s.get("p50"), "p95": s.get("p95"),
                     "p95 95% CI": f"{_fmt(pci[0])} - {_fmt(pci[1])}"})
    df = pd.DataFrame(rows, columns=["output", "mean", "mean 95% CI", "std", "p5", "p50", "p95", "p95 95% CI"])
    if len(df):  # the headline output first
        df = pd.concat([df[df["output"] == "energy_per_km_kwh"], df[df["output"] != "energy_per_km_kwh"]])
    return df.set_index("output")


def nominal_table(nominal: Mapping[str, tuple[dict, pd.DataFrame]]) -> pd.DataFrame:
    """The nominal runs' scalar outputs, one column per cycle, with the paper's kWh/km beside ours."""
    keys = ["energy_per_km_kwh", "distance_km", "duration_s", "peak_power_kw", "peak_regen_power_kw",
            "aux_energy_kwh", "regen_energy_kwh", "final_soc", "min_voltage_v", "speed_rmse_kmh",
            "energy_balance_residual"]
    rows = {}
    for name, (s, _) in nominal.items():
        row = {"paper kWh/km": PAPER_ENERGY_BY_CYCLE.get(name, np.nan)}
        row.update({k: s.get(k, np.nan) for k in keys})
        rows[name] = row
    return pd.DataFrame(rows).rename_axis("output")


def default_out_dir(sweep_dir: str | Path) -> Path:
    """``reports/<sweep folder name>`` under the current directory."""
    return Path("reports") / Path(sweep_dir).resolve().name


def _nominal_params_config(manifest: Mapping[str, Any], params, config):
    if params is None and isinstance(manifest.get("params"), Mapping):
        from ..params import load_params

        params = load_params(overrides=manifest["params"])
    if config is None and isinstance(manifest.get("config"), Mapping):
        from ..model import SimConfig

        fields = {f.name for f in dataclasses.fields(SimConfig)}
        config = SimConfig(**{k: v for k, v in manifest["config"].items() if k in fields})
    return params, config
