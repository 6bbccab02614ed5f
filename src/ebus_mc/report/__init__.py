"""The HTML report: a sweep folder (and optionally a sensitivity folder) in, PNGs and index.html out.

Data flow::

    sweep_dir/ samples.parquet, summary.json, manifest.json, traces/*.parquet
        --load_sweep--> SweepData                                    (report.data)
    reference / best / worst cycles --nominal_runs(params, config, cycles)--> {name: (scalars, traces)}
    SweepData + nominal runs --paper_figures / sweep_figures--> PNGs + FigureEntry  (report.figures,
                                                                 drawn with report.plots)
    tables + figure entries --build_report--> out_dir/ *.png, *.csv, index.html    (report.page)
    samples + a measured metaData file (measured=) --fleet.compare_fleet--> fleet_comparison.json,
                                                 fleet_measured_vs_simulated.png    (report.fleet)

Everything here is plain Python, pandas and matplotlib (Agg canvases, no
pyplot state). The only model call is in ``nominal_runs``, so tests and
notebooks can pass their own ``nominal`` runs to ``build_report``. The page
uses relative paths only and loads nothing from outside its folder. The
paper's numbers come from ``data/paper_reference.toml`` (``ebus_mc.paper``).
"""

from __future__ import annotations

# Lazy imports: start-up time: the block report, the fleet section and their readers load only for such a folder

import datetime as _dt
import html
import shutil
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from .._version import __version__
from ..cycles.core import Cycle
from ._format import _fmt, _numbers
from .data import (NOMINAL_CYCLES, PAPER_AUX_POWER_KW, PAPER_CYCLE_INPUTS, PAPER_ENERGY_BY_CYCLE, TRACE_NAMES,
                   ReportError, SweepData, _nominal_params_config, _read_json, cycle_inputs_table,
                   default_out_dir, load_cycles, load_sweep, nominal_runs, nominal_table, summary_table)
from .figures import FigureEntry, copy_sensitivity, paper_figures, sweep_figures
from .page import _CSS, _cycle_note, _figure_html, _html_table, _manifest_html, _spec_name, _status_html, _url, figures_in

__all__ = ["NOMINAL_CYCLES", "PAPER_AUX_POWER_KW", "PAPER_CYCLE_INPUTS", "PAPER_ENERGY_BY_CYCLE", "TRACE_NAMES",
           "FigureEntry", "ReportError", "SweepData", "build_report", "cycle_inputs_table", "default_out_dir",
           "figures_in", "load_cycles", "load_sweep", "nominal_runs", "nominal_table", "summary_table"]


def _note(missing: list[str], strict: bool, msg: str) -> None:
    if strict:
        raise ReportError(msg)
    missing.append(msg)
    warnings.warn(f"report: {msg}", stacklevel=3)


_GENERATED = ("fig*.png", "mc_*.png", "fleet_*.png", "fleet_comparison.json", "fleet_*.csv", "index.html",
              "nominal_runs.csv", "cycle_inputs.csv", "summary_table.csv")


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
                 params=None, config=None, dpi: int = 110, strict: bool = False,
                 measured: str | Path | None = None) -> Path:
    """Write the report of a sweep folder; return the path of its index.html.

    ``out_dir`` defaults to ``reports/<sweep folder name>``. ``sensitivity_dir``
    (its PNGs and CSV tables are included) defaults to ``sweep_dir/sensitivity``
    when that exists. ``nominal`` ({name: (scalars, traces)} for ``reference``,
    ``best``, ``worst``) defaults to ``nominal_runs(params, config, nominal_cycles)``
    with the manifest's parameters and simulation settings; ``cycles`` ({name:
    Cycle}, for the inputs table) defaults to ``nominal_cycles`` and the sweep's
    cycle.
    Parts that cannot be made are listed at the top of the page and warned
    about; with ``strict=True`` they raise instead. A block sweep folder
    (``ebus-mc block``) gets the block report instead (``report.blocks``).
    ``measured`` (a ZTBus metaData CSV of measured missions) adds the section "Measured fleet vs
    simulated" (``report.fleet``; ``fleet_comparison.json``); a file that cannot be read raises
    ``fleet.FleetError`` before anything is simulated or written.
    """
    from ..sizing.folder import is_block_folder

    if is_block_folder(sweep_dir):  # a block sweep (ebus-mc block) has its own page
        from .blocks import build_block_report

        return build_block_report(sweep_dir, Path(out_dir) if out_dir is not None else default_out_dir(sweep_dir),
                                  dpi=dpi, strict=strict)
    sweep = load_sweep(sweep_dir)
    fleet_data = None
    if measured is not None:  # bad input fails here, before the nominal runs
        from ..measured.fleet import compare_fleet, read_fleet_metadata

        measured_fleet = read_fleet_metadata(measured)
        fleet_data = (measured_fleet, compare_fleet(sweep.samples, measured_fleet, sweep.manifest,
                                                    sweep=str(sweep_dir)))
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
        sweep_figs = sweep_figures(sweep, out, dpi)
    paper_figs = []
    if nominal:
        absent = [k for k in NOMINAL_CYCLES if k not in nominal]
        if absent:
            _note(missing, strict, f"paper figures: no nominal run on {', '.join(absent)}")
        if "reference" in nominal:
            paper_figs = _attempt("paper figures 7-13", lambda: paper_figures(nominal, out, dpi)) or []
            ntab = nominal_table(nominal)
            ntab.to_csv(out / "nominal_runs.csv")
    inputs = _attempt("cycle inputs table (Table 6)", lambda: cycle_inputs_table(cycles)) if cycles else None
    if inputs is not None:
        inputs.to_csv(out / "cycle_inputs.csv")
    stab = summary_table(sweep.summary)
    stab.to_csv(out / "summary_table.csv")

    fleet_html = ""
    if fleet_data is not None:
        from .fleet import fleet_section

        fleet_html = fleet_section(sweep, *fleet_data, out, dpi)

    sens_dir = Path(sensitivity_dir) if sensitivity_dir is not None else Path(sweep_dir) / "sensitivity"
    sens_figs, sens_tables = [], []
    if sensitivity_dir is not None or sens_dir.is_dir():
        sens_figs, sens_tables = copy_sensitivity(sens_dir, out)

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
             "<a href='#cycles'>cycle inputs</a>" + ("<a href='#fleet'>measured fleet</a>" if fleet_html else "")
             + ("<a href='#sensitivity'>sensitivity</a>" if sens_figs or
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
    if fleet_html:
        parts.append(fleet_html)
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
