"""The HTML report: a sweep folder (and optionally a sensitivity folder) in, PNGs and index.html out.

Data flow::

    sweep_dir/ samples.parquet, summary.json, manifest.json, traces/*.parquet
        --load_sweep--> SweepData
    reference / best / worst cycles --nominal_runs(params, config, cycles)--> {name: (scalars, traces)}
    SweepData + nominal runs + cycles --build_report--> out_dir/ *.png, *.csv, index.html

Everything here is plain Python, pandas and matplotlib (Agg canvases, no
pyplot state). The only model call is in ``nominal_runs``, so tests and
notebooks can pass their own ``nominal`` runs to ``build_report``. The page
uses relative paths only and loads nothing from outside its folder.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import html
import json
import math
import shutil
import urllib.parse
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import __version__, plots
from .cycles.core import Cycle

#: The cycles of the paper's nominal runs: the validation route and the synthetic extremes.
NOMINAL_CYCLES = ("reference", "best", "worst")

#: Quantile-sample traces a sweep writes (docs/INTERFACES.md), in drawing order.
TRACE_NAMES = ("p05", "p50", "p95", "best", "worst")

#: The paper's cycle inputs (Vepsalainen et al. 2018): Table 2 for the measured
#: Tapiola-Friisila route, Table 6 for the synthetic best and worst cases, and
#: /work/shared/reference/validation-route-facts.md for the route's standstill
#: share, grade range and elevation. Keys are those of ``cycles.stats.cycle_stats``
#: (grades here in percent); rows of ``cycle_inputs_table``.
PAPER_CYCLE_INPUTS: dict[str, dict[str, float]] = {
    "reference": {"duration_s": 1548.0, "distance_km": 10.4, "mean_speed_kmh": 24.2, "max_speed_kmh": 59.0,
                  "stops": 18, "stops_per_km": 1.7, "max_accel_mps2": 1.67, "max_decel_mps2": 2.57,
                  "standstill_share_pct": 13.0, "min_grade_pct": -4.8, "max_grade_pct": 4.5,
                  "elevation_min_m": -4.0, "elevation_max_m": 8.0, "elevation_net_m": -1.0,
                  "total_climb_m": 60.0},
    "best": {"distance_km": 10.4, "mean_speed_kmh": 31.2, "stops_per_km": 0.85, "max_accel_mps2": 0.5,
             "max_decel_mps2": 0.5, "min_grade_pct": -15.0},
    "worst": {"distance_km": 10.4, "mean_speed_kmh": 18.7, "stops_per_km": 3.4, "max_accel_mps2": 1.0,
              "max_decel_mps2": 1.0, "max_grade_pct": 15.0},
}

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

_PAPER_ENERGY = {"reference": plots.PAPER_ENERGY_PER_KM_KWH["nominal simulated"],
                 "best": plots.PAPER_ENERGY_PER_KM_KWH["best"],
                 "worst": plots.PAPER_ENERGY_PER_KM_KWH["worst"]}

#: Measured auxiliary power on the validation route (validation-route-facts.md), kW.
PAPER_AUX_POWER_KW = {"mean": 2.6, "p5": 0.3, "p95": 7.7, "max": 9.0}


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
    by ``Cycle.name``). ``params=None`` / ``config=None`` take the model's defaults.
    """
    from .model import run

    out = {}
    for c in cycles:
        if isinstance(c, (str, Path)):
            from .cycles.io import load_cycle

            cycle = load_cycle(c)
        else:
            cycle = c
        key = c if isinstance(c, str) else cycle.name
        scalars, traces = run(cycle, params, config, trace=True)
        out[key] = ({k: float(np.asarray(v)) for k, v in scalars.items()}, traces)
    return out


def load_cycles(names: Sequence[str], fallbacks: Mapping[str, str] | None = None) -> dict[str, Cycle]:
    """Built-in or file cycles by name (or by ``fallbacks[name]``, e.g. a file path); others are left out."""
    from .cycles.io import load_cycle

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
    from .cycles.stats import cycle_stats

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


# --- figures ---------------------------------------------------------------------------------

@dataclasses.dataclass
class FigureEntry:
    file: str      # relative to the report folder
    title: str
    caption: str
    numbers: str = ""   # HTML fragment (escaped) with the figure's numbers


def _figure(nrows: int = 1, height: float = 3.6, width: float = 8.0, sharex: bool = False):
    fig = Figure(figsize=(width, height * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axes


def _save(fig: Figure, out_dir: Path, name: str, dpi: int) -> str:
    fig.savefig(out_dir / name, dpi=dpi)
    return name


def _fmt(x: Any, digits: int = 4) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return html.escape(str(x))
    if not math.isfinite(v):
        return "-"
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def _numbers(pairs: Sequence[tuple[str, Any]]) -> str:
    return "; ".join(f"{html.escape(k)}: <b>{v if isinstance(v, str) else _fmt(v)}</b>" for k, v in pairs)


def _col(df: pd.DataFrame, name: str) -> np.ndarray:
    return df[name].to_numpy(dtype=float) if name in df.columns else np.array([np.nan])


def _paper_figures(nominal: Mapping[str, tuple[dict, pd.DataFrame]], out: Path, dpi: int) -> list[FigureEntry]:
    entries = []
    ref_s, ref = nominal["reference"]
    cases = {k: nominal[k][1] for k in ("best", "worst") if k in nominal}

    fig, (ax,) = _figure()
    plots.speed_tracking(ref, ax)
    ax.set_title("Reference cycle: speed command and simulated speed")
    err = _col(ref, "speed_kmh") - _col(ref, "speed_cmd_kmh")
    entries.append(FigureEntry(_save(fig, out, "fig07_speed.png", dpi), "Fig. 7 - speed tracking",
                               "Speed command of the reference cycle and the simulated bus speed.",
                               _numbers([("speed RMSE (km/h, model output)", ref_s.get("speed_rmse_kmh", np.nan)),
                                         ("RMSE on the 1 s trace (km/h)", float(np.sqrt(np.nanmean(err**2)))),
                                         ("max speed (km/h)", float(np.nanmax(_col(ref, "speed_kmh"))))])))

    fig, axes = _figure(3, height=2.4, sharex=True)
    plots.battery_voltage(ref, axes[0])
    plots.battery_current(ref, axes[1])
    plots.battery_soc(ref, axes[2])
    for ax in axes[:-1]:
        ax.set_xlabel("")
    axes[0].set_title("Reference cycle: battery voltage, current and SOC")
    soc = plots.soc_percent(_col(ref, "soc"))
    entries.append(FigureEntry(_save(fig, out, "fig08_battery.png", dpi), "Fig. 8 - battery voltage, current, SOC",
                               "Simulated battery terminal voltage, current (positive = discharge) and state of charge "
                               "on the reference cycle.",
                               _numbers([("min voltage (V)", float(np.nanmin(_col(ref, "battery_voltage_v")))),
                                         ("max current (A)", float(np.nanmax(_col(ref, "battery_current_a")))),
                                         ("min current (A)", float(np.nanmin(_col(ref, "battery_current_a")))),
                                         ("SOC start -> end (%)", f"{_fmt(soc[0])} -> {_fmt(soc[-1])}")])))

    fig, (ax,) = _figure()
    plots.aux_power(ref, ax)
    ax.set_title("Reference cycle: auxiliary power")
    aux = _col(ref, "aux_power_kw")
    p = PAPER_AUX_POWER_KW
    entries.append(FigureEntry(_save(fig, out, "fig09_aux_power.png", dpi), "Fig. 9 - auxiliary power",
                               "Auxiliary power used in the reference run. The measured trace of the validation "
                               f"route had mean {p['mean']} kW, 5-95 % range {p['p5']}-{p['p95']} kW, "
                               f"max {p['max']} kW (validation-route facts).",
                               _numbers([("mean (kW)", float(np.nanmean(aux))),
                                         ("p5 - p95 (kW)", f"{_fmt(np.nanquantile(aux, 0.05))} - "
                                                           f"{_fmt(np.nanquantile(aux, 0.95))}"),
                                         ("max (kW)", float(np.nanmax(aux)))])))

    fig, (ax,) = _figure()
    plots.battery_power(ref, ax, window=(100.0, 300.0))
    ax.set_title("Reference cycle: battery power, 100-300 s")
    t = _col(ref, "time_s")
    win = _col(ref, "battery_power_kw")[(t >= 100) & (t <= 300)]
    entries.append(FigureEntry(_save(fig, out, "fig10_battery_power_100_300s.png", dpi),
                               "Fig. 10 - battery power, 100-300 s",
                               "Simulated battery power over the paper's window. The paper compares it with the "
                               "measured power (RMSE 9.72 kW, 39.4 % of the mean absolute power); the measured "
                               "trace is not available here.",
                               _numbers([("mean (kW)", float(np.nanmean(win)) if win.size else np.nan),
                                         ("mean |P| (kW)", float(np.nanmean(np.abs(win))) if win.size else np.nan),
                                         ("peak (kW)", float(np.nanmax(win)) if win.size else np.nan),
                                         ("peak regen (kW)", float(np.nanmin(win)) if win.size else np.nan)])))

    if cases:
        fig, axes = _figure(2, height=3.0)
        plots.speed_profiles(cases, axes[0], column="speed_cmd_kmh")
        plots.elevation_profiles(cases, axes[1])
        axes[0].set_title("Best- and worst-case cycles: speed command and elevation")
        nums = []
        for k, tr in cases.items():
            e = _col(tr, "elevation_m")
            nums.append((f"{k}: elevation range (m)", f"{_fmt(np.nanmin(e))} .. {_fmt(np.nanmax(e))}"))
            nums.append((f"{k}: duration (s)", float(np.nanmax(_col(tr, "time_s")))))
        entries.append(FigureEntry(_save(fig, out, "fig11_best_worst_speed_elevation.png", dpi),
                                   "Fig. 11 - best and worst speed and elevation",
                                   "Speed command against time and elevation against distance of the synthetic "
                                   "best- and worst-case cycles.", _numbers(nums)))

    sim = {"nominal": ref_s.get("energy_per_km_kwh", np.nan)}
    sim.update({k: nominal[k][0].get("energy_per_km_kwh", np.nan) for k in cases})
    fig, (ax,) = _figure(height=4.0)
    plots.consumption_bars(sim, ax)
    ax.set_title("Energy consumption: ebus-mc and the paper")
    nums = []
    for k, v in sim.items():
        pk = "reference" if k == "nominal" else k
        pv = _PAPER_ENERGY.get(pk, np.nan)
        nums.append((f"{k} (kWh/km)", f"{_fmt(v)} (paper {_fmt(pv)}, {_fmt(100 * (v / pv - 1), 3)} %)"))
    entries.append(FigureEntry(_save(fig, out, "fig12_consumption.png", dpi), "Fig. 12 - consumption",
                               "Energy per km of the nominal run on the reference cycle and of the best and worst "
                               "cycles, beside the paper's values (nominal measured 0.7009, simulated 0.7002, "
                               "best 0.19, worst 1.34 kWh/km).", _numbers(nums)))

    if cases:
        fig, (ax,) = _figure()
        plots.power_comparison(cases, ax, window=(100.0, 300.0))
        ax.set_title("Best- and worst-case cycles: battery power, 100-300 s")
        nums = [(f"{k}: peak power over the run (kW)", nominal[k][0].get("peak_power_kw", np.nan)) for k in cases]
        entries.append(FigureEntry(_save(fig, out, "fig13_best_worst_power_100_300s.png", dpi),
                                   "Fig. 13 - best vs worst power, 100-300 s",
                                   "Battery power of the best- and worst-case runs over 100-300 s. The paper finds "
                                   "the best case needs about half the worst case's peak power.", _numbers(nums)))
    return entries


def _sweep_figures(sweep: SweepData, out: Path, dpi: int) -> list[FigureEntry]:
    entries = []
    ok = sweep.ok
    n_all, n_ok = len(sweep.samples), len(ok)
    e = ok["energy_per_km_kwh"].to_numpy(dtype=float)
    stats = sweep.summary.get("outputs", {}).get("energy_per_km_kwh", {})
    qs = {k: float(np.quantile(e, q)) for k, q in plots.DEFAULT_QUANTILES.items()} if e.size else {}
    qnums = _numbers([(k, v) for k, v in qs.items()] + [("mean", float(np.mean(e)) if e.size else np.nan),
                                                         ("samples used (status ok)", f"{n_ok} of {n_all}")])

    fig, (ax,) = _figure()
    plots.energy_histogram(e, ax)
    ax.set_title("Monte Carlo: energy consumption")
    entries.append(FigureEntry(_save(fig, out, "mc_energy_histogram.png", dpi), "Energy consumption: histogram",
                               "Per-sample kWh/km of the sweep (samples with status ok) with p5, p50 and p95.", qnums))

    fig, (ax,) = _figure()
    plots.energy_cdf(e, ax)
    ax.set_title("Monte Carlo: energy consumption, empirical CDF")
    entries.append(FigureEntry(_save(fig, out, "mc_energy_cdf.png", dpi), "Energy consumption: CDF",
                               "Empirical cumulative distribution of kWh/km with p5, p50 and p95.", qnums))

    if sweep.traces:
        def _trace_numbers(col: str, fn) -> str:
            return _numbers([(f"{k}", fn(_col(tr, col))) for k, tr in sweep.traces.items()])

        fig, (ax,) = _figure()
        plots.soc_envelope(sweep.traces, ax)
        ax.set_title("Quantile samples: SOC over time")
        entries.append(FigureEntry(
            _save(fig, out, "mc_envelope_soc.png", dpi), "SOC of the quantile samples",
            "SOC over time of the samples whose kWh/km sits at p5, p50 and p95 (and the lowest and highest "
            "samples); the band spans these samples, it is not a pointwise quantile over all samples.",
            "final SOC (%) - " + _trace_numbers("soc", lambda s: float(plots.soc_percent(s)[-1]))))

        fig, (ax,) = _figure()
        plots.power_envelope(sweep.traces, ax)
        ax.set_title("Quantile samples: battery power over time")
        entries.append(FigureEntry(
            _save(fig, out, "mc_envelope_power.png", dpi), "Battery power of the quantile samples",
            "Battery power over time of the same quantile samples; band as above.",
            "peak power (kW) - " + _trace_numbers("battery_power_kw", lambda p: float(np.nanmax(p)))))

    fig, axes = _figure(2, height=3.0, sharex=True)
    plots.convergence(e, axes[0], statistic="mean", final_ci=stats.get("mean_ci"))
    plots.convergence(e, axes[1], statistic="p95", final_ci=stats.get("p95_ci"))
    axes[0].set_xlabel("")
    axes[0].set_title("Convergence of the mean and p95 of kWh/km against N (sample order)")
    run_mean = plots.running_statistic(e, "mean")
    half = float((run_mean["hi"] - run_mean["lo"]).iloc[-1] / 2) if len(run_mean) else np.nan
    entries.append(FigureEntry(_save(fig, out, "mc_convergence.png", dpi), "Convergence against N",
                               "Running mean (with a 95 % normal interval) and running p95 of kWh/km over the first "
                               "N samples in sample order (status ok only); the orange band is the interval from "
                               "summary.json.",
                               _numbers([("final mean", float(np.mean(e)) if e.size else np.nan),
                                         ("95 % half-width of the mean", half),
                                         ("final p95", qs.get("p95", np.nan))])))

    if "peak_power_kw" in ok.columns:
        pk = ok["peak_power_kw"].to_numpy(dtype=float)
        fig, (ax,) = _figure()
        plots.peak_power_histogram(pk, ax)
        ax.set_title("Monte Carlo: peak battery power")
        entries.append(FigureEntry(_save(fig, out, "mc_peak_power.png", dpi), "Peak power distribution",
                                   "Per-sample peak battery power (kW) with p5, p50 and p95.",
                                   _numbers([(k, float(np.quantile(pk, q))) for k, q in
                                             plots.DEFAULT_QUANTILES.items()] if pk.size else [])))
    return entries


# --- sensitivity -----------------------------------------------------------------------------

def _sensitivity(sens_dir: Path, out: Path) -> tuple[list[FigureEntry], list[tuple[str, pd.DataFrame]]]:
    if not sens_dir.is_dir():
        raise ReportError(f"{sens_dir}: sensitivity folder not found")
    dest = out / "sensitivity"
    dest.mkdir(parents=True, exist_ok=True)
    figs, tables = [], []
    for png in sorted(sens_dir.rglob("*.png")):
        rel = png.relative_to(sens_dir)
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(png, target)
        figs.append(FigureEntry(target.relative_to(out).as_posix(), f"Sensitivity: {rel.as_posix()}",
                                f"Copied from {sens_dir.name}/{rel.as_posix()}."))
    for csv in sorted(sens_dir.rglob("*.csv")):
        rel = csv.relative_to(sens_dir)
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(csv, target)
        try:
            tables.append((target.relative_to(out).as_posix(), pd.read_csv(csv)))
        except Exception as e:  # noqa: BLE001 - show the file rather than fail the whole report
            tables.append((target.relative_to(out).as_posix(), pd.DataFrame({"error": [f"not readable: {e}"]})))
    return figs, tables


# --- HTML ------------------------------------------------------------------------------------

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1100px;padding:1em 2em;
color:#222;line-height:1.4}
h1{margin-bottom:.2em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em} th,td{border:1px solid #ccc;padding:.2em .5em;
text-align:right} th{background:#f2f2f2} td:first-child,th:first-child{text-align:left}
figure{margin:1.2em 0;padding:.6em;border:1px solid #e4e4e4;border-radius:4px}
figure img{max-width:100%;height:auto;display:block} figcaption{font-size:.9em;margin-top:.4em}
.numbers{font-size:.88em;color:#333;margin-top:.3em} .note{background:#fff6d6;border:1px solid #e6cf7a;
padding:.6em 1em;border-radius:4px} .missing{background:#fde2e2;border:1px solid #e08a8a;padding:.6em 1em;
border-radius:4px} pre{background:#f6f6f6;padding:.6em;overflow-x:auto;font-size:.8em;white-space:pre-wrap}
nav a{margin-right:1em} .tw{overflow-x:auto;max-width:100%} table.left td{text-align:left;word-break:break-all}
"""


def _html_table(df: pd.DataFrame, index: bool = True, max_rows: int | None = None, css: str = "") -> str:
    shown = df if max_rows is None else df.head(max_rows)
    if index:  # the index as a plain first column: no extra header row for its name
        shown = shown.reset_index()
    text = shown.to_html(index=False, border=0, na_rep="-", escape=True, classes=css or None,
                         float_format=lambda v: _fmt(v))
    text = f"<div class='tw'>{text}</div>"
    if max_rows is not None and len(df) > max_rows:
        text += f"<p class='numbers'>first {max_rows} of {len(df)} rows shown</p>"
    return text


def _url(rel_path: str) -> str:
    """A relative file path as an attribute-safe relative URL (spaces and the like percent-encoded)."""
    return html.escape(urllib.parse.quote(rel_path), quote=True)


def _figure_html(f: FigureEntry) -> str:
    numbers = f"<div class='numbers'>{f.numbers}</div>" if f.numbers else ""
    return (f"<figure><img src=\"{_url(f.file)}\" alt=\"{html.escape(f.title, quote=True)}\">"
            f"<figcaption><b>{html.escape(f.title)}.</b> {html.escape(f.caption)}{numbers}</figcaption></figure>")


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
        row = {"paper kWh/km": _PAPER_ENERGY.get(name, np.nan)}
        row.update({k: s.get(k, np.nan) for k in keys})
        rows[name] = row
    return pd.DataFrame(rows).rename_axis("output")


def _cycle_note(cycles: Mapping[str, Cycle], manifest: Mapping[str, Any]) -> str:
    ref = cycles.get("reference")
    if ref is None or ref.synthesized:
        head = ("<b>The reference cycle is SYNTHESIZED</b> from the paper's route statistics (Table 2 and the "
                "validation-route facts: length, duration, stops, speeds, grade range and climb); it is "
                "<b>not the measured Tapiola-Friisil&auml; trace</b>, which may not be redistributed. Nominal "
                "figures therefore compare with the paper's numbers, not with its measured curves.")
    else:
        head = (f"The reference cycle is read from {html.escape(ref.source or 'a file')} "
                "(marked as not synthesized).")
    lines = [head]
    for name, c in cycles.items():
        if name == "reference":
            continue
        kind = "SYNTHESIZED" if c.synthesized else "from a file"
        lines.append(f"Cycle <b>{html.escape(name)}</b>: {kind} ({html.escape(c.source or '-')}).")
    mc = manifest.get("cycle", {}) if isinstance(manifest.get("cycle"), Mapping) else {}
    if mc:
        syn = mc.get("synthesized")
        sha = str(mc.get("sha256", "-"))
        same = ""
        if mc.get("name") in cycles and sha != "-":
            try:
                from .results import cycle_hash

                same = (" - the same cycle as the one above" if cycle_hash(cycles[mc["name"]]) == sha else
                        " - <b>not</b> the cycle of that name above (different sha256): the paper figures and "
                        "the inputs table use the built-in one")
            except ImportError:
                pass
        lines.append(f"Sweep cycle <b>{html.escape(str(mc.get('name', '?')))}</b>: "
                     f"{'SYNTHESIZED' if syn else 'from a file' if syn is not None else 'origin not recorded'}"
                     f" (sha256 {html.escape(sha[:16])}...){same}.")
    return "<div class='note'>" + "<br>".join(lines) + "</div>"


def _manifest_html(manifest: Mapping[str, Any], timings: Mapping[str, Any] | None = None) -> str:
    rows = []
    for key, value in manifest.items():
        if key == "params" or (key == "spec" and isinstance(value, Mapping)):
            continue
        text = value if isinstance(value, str) else json.dumps(value, default=str)
        if len(text) > 400:
            text = text[:400] + " ..."
        rows.append({"field": key, "value": text})
    spec = manifest.get("spec")
    if isinstance(spec, Mapping):
        rows.insert(0, {"field": "spec", "value": f"{spec.get('name', '?')} ({spec.get('path', '-')}): "
                                                   f"{spec.get('description', '')}"})
    if timings:
        rows.append({"field": "timings (timings.json)", "value": json.dumps(timings, default=str)})
    out = _html_table(pd.DataFrame(rows, columns=["field", "value"]), index=False, css="left")
    if isinstance(spec, Mapping) and isinstance(spec.get("factors"), Mapping):
        frows = [{"factor": name, **{k: (v if isinstance(v, (str, int, float)) or v is None else json.dumps(v))
                                     for k, v in f.items()}} if isinstance(f, Mapping) else
                 {"factor": name, "definition": json.dumps(f)} for name, f in spec["factors"].items()]
        out += (f"<details><summary>noise factors of the spec ({len(frows)})</summary>"
                f"{_html_table(pd.DataFrame(frows), index=False, css='left')}</details>")
    params = manifest.get("params")
    if isinstance(params, Mapping) and params:
        ptab = pd.DataFrame({"parameter": list(params), "value": [json.dumps(v) for v in params.values()]})
        out += (f"<details><summary>parameters ({len(params)})</summary>"
                f"{_html_table(ptab, index=False, css='left')}</details>")
    out += ("<details><summary>manifest.json as written</summary><pre>"
            f"{html.escape(json.dumps(manifest, indent=2, default=str))}</pre></details>")
    return out


def _status_html(samples: pd.DataFrame) -> str:
    if "status" not in samples.columns:
        return ""
    counts = samples["status"].value_counts()
    return _html_table(counts.rename("samples").rename_axis("status").to_frame())


# --- the whole report ------------------------------------------------------------------------

def default_out_dir(sweep_dir: str | Path) -> Path:
    """``reports/<sweep folder name>`` under the current directory."""
    return Path("reports") / Path(sweep_dir).resolve().name


def _nominal_params_config(manifest: Mapping[str, Any], params, config):
    if params is None and isinstance(manifest.get("params"), Mapping):
        from .params import load_params

        params = load_params(overrides=manifest["params"])
    if config is None and isinstance(manifest.get("config"), Mapping):
        from .model import SimConfig

        fields = {f.name for f in dataclasses.fields(SimConfig)}
        config = SimConfig(**{k: v for k, v in manifest["config"].items() if k in fields})
    return params, config


def _note(missing: list[str], strict: bool, msg: str) -> None:
    if strict:
        raise ReportError(msg)
    missing.append(msg)
    warnings.warn(f"report: {msg}", stacklevel=3)


_GENERATED = ("fig*.png", "mc_*.png", "index.html", "nominal_runs.csv", "cycle_inputs.csv", "summary_table.csv")


def _clear_previous_report(out: Path) -> None:
    """Remove what an earlier report wrote into ``out`` (only if it holds one), so nothing stale is left."""
    if not (out / "index.html").is_file():
        return
    for pattern in _GENERATED:
        for f in out.glob(pattern):
            f.unlink()
    if (out / "sensitivity").is_dir():
        shutil.rmtree(out / "sensitivity")


def build_report(sweep_dir: str | Path, out_dir: str | Path | None = None,
                 sensitivity_dir: str | Path | None = None, *,
                 nominal: Mapping[str, tuple[dict, pd.DataFrame]] | None = None,
                 cycles: Mapping[str, Cycle] | None = None,
                 nominal_cycles: Sequence[str | Cycle] = NOMINAL_CYCLES,
                 params=None, config=None, dpi: int = 110, strict: bool = False) -> Path:
    """Write the report of a sweep folder; return the path of its index.html.

    ``out_dir`` defaults to ``reports/<sweep folder name>``. ``sensitivity_dir``
    (its PNGs and CSV tables are included) defaults to ``sweep_dir/sensitivity``
    when that exists. ``nominal`` ({name: (scalars, traces)} for ``reference``,
    ``best``, ``worst``) defaults to ``nominal_runs(params, config, nominal_cycles)``
    with the manifest's parameters and simulation settings; ``cycles`` ({name:
    Cycle}, for the inputs table) defaults to ``nominal_cycles`` and the sweep's
    cycle.
    Parts that cannot be made are listed at the top of the page and warned
    about; with ``strict=True`` they raise instead.
    """
    sweep = load_sweep(sweep_dir)
    out = Path(out_dir) if out_dir is not None else default_out_dir(sweep_dir)
    out.mkdir(parents=True, exist_ok=True)
    missing: list[str] = []

    def _attempt(what: str, fn):
        try:
            return fn()
        except Exception as e:  # noqa: BLE001 - a report with a hole beats no report; strict re-raises
            if strict:
                raise
            msg = f"{what}: {type(e).__name__}: {e}"
            missing.append(msg)
            warnings.warn(f"report: {msg}", stacklevel=3)
            return None

    if nominal is None:
        def _run():
            p, c = _nominal_params_config(sweep.manifest, params, config)
            return nominal_runs(p, c, nominal_cycles)
        nominal = _attempt("nominal runs (paper figures 7-13)", _run)
    if cycles is None:
        given = {c.name: c for c in nominal_cycles if isinstance(c, Cycle)}
        names = [str(c) for c in nominal_cycles if not isinstance(c, Cycle)]
        sweep_cycle = sweep.manifest.get("cycle", {})
        fallbacks = {}
        if isinstance(sweep_cycle, Mapping) and sweep_cycle.get("name"):
            sname = str(sweep_cycle["name"])
            if sname not in names and sname not in given:
                names.append(sname)
                fallbacks[sname] = str(sweep_cycle.get("source") or "")
        cycles = {**given, **(_attempt("cycles for the inputs table",
                                       lambda: load_cycles(names, fallbacks)) or {})}

    _clear_previous_report(out)
    sweep_figs = []
    if len(sweep.ok) == 0:
        _note(missing, strict, "Monte Carlo figures: no sample has status ok")
    else:
        if not sweep.traces:
            _note(missing, strict, f"SOC and power envelopes: no quantile traces in {sweep.path / 'traces'}")
        sweep_figs = _sweep_figures(sweep, out, dpi)
    paper_figs = []
    if nominal:
        absent = [k for k in NOMINAL_CYCLES if k not in nominal]
        if absent:
            _note(missing, strict, f"paper figures: no nominal run on {', '.join(absent)}")
        if "reference" in nominal:
            paper_figs = _attempt("paper figures 7-13", lambda: _paper_figures(nominal, out, dpi)) or []
            ntab = nominal_table(nominal)
            ntab.to_csv(out / "nominal_runs.csv")
    inputs = _attempt("cycle inputs table (Table 6)", lambda: cycle_inputs_table(cycles)) if cycles else None
    if inputs is not None:
        inputs.to_csv(out / "cycle_inputs.csv")
    stab = summary_table(sweep.summary)
    stab.to_csv(out / "summary_table.csv")

    sens_dir = Path(sensitivity_dir) if sensitivity_dir is not None else Path(sweep_dir) / "sensitivity"
    sens_figs, sens_tables = [], []
    if sensitivity_dir is not None or sens_dir.is_dir():
        sens_figs, sens_tables = _sensitivity(sens_dir, out)

    name = Path(sweep_dir).resolve().name
    man = sweep.manifest
    n, failed = sweep.summary.get("n", len(sweep.samples)), sweep.summary.get("failed", "?")
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<meta name='viewport' content='width=device-width, initial-scale=1'>"
             f"<title>ebus-mc report: {html.escape(name)}</title><style>{_CSS}</style></head><body>",
             f"<h1>ebus-mc report: {html.escape(name)}</h1>",
             f"<p>Sweep folder <code>{html.escape(name)}</code>; spec <b>{html.escape(str(_spec_name(man)))}</b>, "
             f"sampler <b>{html.escape(str(man.get('sampler', '?')))}</b>, seed "
             f"<b>{html.escape(str(man.get('seed', '?')))}</b>, N = <b>{html.escape(str(n))}</b>, failed samples "
             f"<b>{html.escape(str(failed))}</b>. Written by ebus-mc {__version__} on "
             f"{_dt.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')}.</p>",
             "<nav><a href='#summary'>summary</a><a href='#mc'>Monte Carlo</a><a href='#paper'>paper figures</a>"
             "<a href='#cycles'>cycle inputs</a>" + ("<a href='#sensitivity'>sensitivity</a>" if sens_figs or
                                                     sens_tables else "") + "<a href='#manifest'>manifest</a></nav>"]
    if missing:
        parts.append("<div class='missing'><b>Not in this report:</b><ul>" +
                     "".join(f"<li>{html.escape(m)}</li>" for m in missing) + "</ul></div>")
    parts.append(_cycle_note(cycles, man))
    parts.append("<h2 id='summary'>Summary (summary.json)</h2>")
    parts.append(f"<p>N = {html.escape(str(n))} samples, of which {html.escape(str(failed))} failed "
                 "(flagged per sample and left out of the statistics). CIs are the sweep's own intervals.</p>")
    parts.append(_html_table(stab))
    parts.append("<p>Sample status counts (samples.parquet):</p>" + _status_html(sweep.samples))
    parts.append("<h2 id='mc'>Monte Carlo results</h2>")
    parts.extend(_figure_html(f) for f in sweep_figs)
    parts.append("<h2 id='paper'>The paper's figures from nominal runs</h2>")
    if paper_figs:
        parts.append("<p>One run per cycle with nominal parameters (the sweep's base parameter set). "
                     "Numbers of these runs (also in <a href='nominal_runs.csv'>nominal_runs.csv</a>):</p>")
        parts.append(_html_table(nominal_table(nominal)))
        parts.extend(_figure_html(f) for f in paper_figs)
    else:
        parts.append("<p class='missing'>No nominal runs: see the list at the top.</p>")
    parts.append("<h2 id='cycles'>Cycle inputs (cf. the paper's Tables 2 and 6)</h2>")
    if inputs is not None:
        parts.append("<p>From <code>cycle_stats</code> of each cycle used, beside the paper's values where it "
                     "gives one (Table 2: measured route; Table 6: synthetic best and worst cases). Also in "
                     "<a href='cycle_inputs.csv'>cycle_inputs.csv</a>.</p>")
        parts.append(_html_table(inputs))
    else:
        parts.append("<p class='missing'>No cycle inputs table: see the list at the top.</p>")
    if sens_figs or sens_tables:
        parts.append(f"<h2 id='sensitivity'>Sensitivity ({html.escape(sens_dir.name)})</h2>")
        parts.extend(_figure_html(f) for f in sens_figs)
        for rel, df in sens_tables:
            parts.append(f"<h3>{html.escape(rel)}</h3>" + _html_table(df, index=False, max_rows=40) +
                         f"<p><a href=\"{_url(rel)}\">{html.escape(rel)}</a></p>")
    parts.append("<h2 id='manifest'>Manifest (manifest.json)</h2>")
    timings = _read_json(Path(sweep_dir) / "timings.json") if (Path(sweep_dir) / "timings.json").is_file() else None
    parts.append(_manifest_html(man, timings))
    parts.append("</body></html>")
    index = out / "index.html"
    index.write_text("\n".join(parts), encoding="utf-8")
    return index


def _spec_name(manifest: Mapping[str, Any]) -> str:
    spec = manifest.get("spec", "?")
    if isinstance(spec, Mapping):
        return str(spec.get("name", spec.get("path", "(inline spec)")))
    return str(spec)


def figures_in(index_html: str | Path) -> list[str]:
    """The image files an index.html references (paths relative to its folder), in page order."""
    import re

    text = Path(index_html).read_text(encoding="utf-8")
    return [urllib.parse.unquote(html.unescape(m)) for m in re.findall(r"<img[^>]*\bsrc=\"([^\"]+)\"", text)]
