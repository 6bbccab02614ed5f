"""The report of a network sweep: a route map coloured by p95 kWh/km, per-route distributions, blocks ranked.

    network sweep folder (trips.parquet, blocks.parquet, network_summary.json) + its network (manifest)
        --> network_map.png, network_routes.png, network_blocks.png, blocks/<worst block>/block_*.png,
            infeasible.csv, index.html

The map is drawn offline from the shapes (matplotlib, longitude scaled by cos(latitude)); no tile server.
The worst block's charts are the block report's (``report.blocks.block_figures``).
"""

from __future__ import annotations

# Lazy imports: start-up time (matplotlib and the sweep modules load only when a report is drawn)

import html
import json
from pathlib import Path

import numpy as np
import pandas as pd


def route_map(shapes: pd.DataFrame, value_of_shape: dict, ax=None, label: str = "p95 energy (kWh/km)"):
    """Each shape as a line coloured by its value (kWh/km); returns the Axes (its LineCollection first)."""
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    if ax is None:
        from .figures import _figure

        _, (ax,) = _figure(height=6.0, width=8.0)
    segs, vals = [], []
    for sid, g in shapes.groupby("shape_id", sort=True):
        if sid not in value_of_shape or not np.isfinite(value_of_shape[sid]):
            continue
        segs.append(np.column_stack([g["lon"].to_numpy(float), g["lat"].to_numpy(float)]))
        vals.append(float(value_of_shape[sid]))
    vals = np.asarray(vals)
    norm = Normalize(vmin=float(vals.min()), vmax=float(vals.max()) if vals.max() > vals.min() else vals.min() + 1e-6)
    lc = LineCollection(segs, array=vals, cmap=colormaps["viridis"], norm=norm, linewidths=1.6)
    ax.add_collection(lc)
    allxy = np.concatenate(segs)
    pad = 0.02 * max(np.ptp(allxy[:, 0]), np.ptp(allxy[:, 1]), 1e-4)
    ax.set_xlim(allxy[:, 0].min() - pad, allxy[:, 0].max() + pad)
    ax.set_ylim(allxy[:, 1].min() - pad, allxy[:, 1].max() + pad)
    ax.set_aspect(1.0 / np.cos(np.radians(float(allxy[:, 1].mean()))))
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.figure.colorbar(lc, ax=ax, label=label)
    return ax


def route_distributions(trips: pd.DataFrame, ax=None):
    """Box plot of kWh/km per route and direction, the samples that ran cleanly; returns the Axes."""
    if ax is None:
        from .figures import _figure

        _, (ax,) = _figure(height=4.0, width=10.0)
    ok = trips[trips["status"] == "ok"]
    groups = [(f"{r} / {d}", g["energy_per_km_kwh"].to_numpy(float))
              for (r, d), g in ok.groupby(["route_short_name", "direction_id"], sort=True)]
    ax.boxplot([g for _, g in groups], whis=(5, 95), showfliers=False)
    ax.set_xticks(range(1, len(groups) + 1), [k for k, _ in groups], rotation=90, fontsize=7)
    ax.set_ylabel("energy per km (kWh/km)")
    ax.set_xlabel("route / direction (whiskers p5-p95)")
    lo = min(float(np.quantile(g, 0.05)) for _, g in groups)
    hi = max(float(np.quantile(g, 0.95)) for _, g in groups)
    ax.set_ylim(min(0.0, lo), hi * 1.08)
    return ax


def blocks_ranked(blocks: list[dict], ax=None):
    """P(finish) of each block, lowest first (percent); returns the Axes."""
    if ax is None:
        from .figures import _figure

        _, (ax,) = _figure(height=4.0, width=10.0)
    p = np.sort(np.array([100.0 * b["p_finish"] for b in blocks]), kind="stable")
    ax.bar(np.arange(p.size), p, color=np.where(p < 100.0, "#c0392b", "#27ae60"))
    # a block that never finishes (0 %) has no bar: its point on the axis shows it
    ax.plot(np.arange(p.size), p, "o", color="k", ms=4, clip_on=False, zorder=3)
    ax.set_ylim(0.0, 105.0)
    ax.set_xlim(-0.5, p.size - 0.5)
    ax.set_ylabel("P(finish) (%)")
    ax.set_xlabel(f"blocks, ranked by P(finish) ({p.size})")
    return ax


def build_network_report(run_dir: str | Path, out_dir: str | Path | None = None, *, dpi: int = 110) -> Path:
    """Write the report of a network sweep folder into ``out_dir`` (default ``run_dir/report``)."""
    from .figures import _figure, _save
    from ..sizing.analysis import block_outcomes
    from ..sizing.folder import BlockSweep
    from ..networks.day import NetworkSettings, sizing_block, wide
    from ..networks.tables import NetworkError, load_network

    run = Path(run_dir)
    for f in ("trips.parquet", "network_summary.json", "manifest.json"):
        if not (run / f).is_file():
            raise NetworkError(f"{run}: not a network sweep folder ({f} missing; run 'ebus-mc network sweep')")
    out = Path(out_dir) if out_dir is not None else run / "report"
    out.mkdir(parents=True, exist_ok=True)
    summary = json.loads((run / "network_summary.json").read_text())
    manifest = json.loads((run / "manifest.json").read_text())
    trips = pd.read_parquet(run / "trips.parquet")
    net_meta = manifest["network"]
    shapes = None
    net = None
    net_dir = manifest.get("network_folder")
    if net_dir and Path(net_dir).is_dir():
        net = load_network(net_dir)
        shapes = net.shapes
    figs = []
    if shapes is not None:
        p95 = {(r["route_id"], r["direction_id"]): r["energy_per_km_kwh"]["p95"] for r in summary["routes"]}
        shape_val = {}
        for (rid, d, sid), _ in net.trips.groupby(["route_id", "direction_id", "shape_id"]):
            v = p95.get((rid, d))
            if v is not None:
                shape_val[sid] = max(v, shape_val.get(sid, -np.inf))
        fig, (ax,) = _figure(height=6.5, width=5.5)
        route_map(shapes, shape_val, ax)
        ax.set_title("Routes coloured by the p95 energy per km of their trips")
        figs.append((_save(fig, out, "network_map.png", dpi), "Route map",
                     "Each shape coloured by the p95 kWh/km of its route and direction (samples with status ok)."))
    fig, (ax,) = _figure(height=4.5, width=10.0)
    route_distributions(trips, ax)
    ax.set_title("Energy per km by route and direction")
    figs.append((_save(fig, out, "network_routes.png", dpi), "Per-route distributions",
                 "Boxes p25-p75 with the median, whiskers p5-p95, of every trip sample that ran cleanly."))
    fig, (ax,) = _figure(height=4.0, width=10.0)
    blocks_ranked(summary["blocks"], ax)
    ax.set_title("Blocks ranked by their probability of finishing")
    figs.append((_save(fig, out, "network_blocks.png", dpi), "Blocks by P(finish)",
                 "Share of Monte Carlo days each block finishes with the SOC above the floor and every trip ok."))
    # the worst block's charts, as the block report draws them
    if net is not None and summary["blocks"]:
        from .blocks import block_figures

        worst = summary["blocks"][0]
        st = manifest.get("settings") or {}
        settings = NetworkSettings(**{**st, "chargers": tuple(tuple(c) for c in st.get("chargers", ())),
                                      "soc_window": tuple(st.get("soc_window", (0.1, 0.9))),
                                      "per_block_factors": tuple(st.get("per_block_factors", ())),
                                      "depot": None if st.get("depot") is None else tuple(st["depot"])})
        blk, _ = sizing_block(net, worst["block_id"], worst["trips"], settings)
        dh_file = run / "deadheads.parquet"
        dh = pd.read_parquet(dh_file) if dh_file.is_file() else None
        rows = wide(trips[trips["block_id"] == worst["block_id"]], blk,
                    None if dh is None else dh[dh["block_id"] == worst["block_id"]])
        rows = pd.concat([rows, block_outcomes(rows, blk)], axis=1)
        bs = BlockSweep(path=run, samples=rows, block=blk, manifest=manifest, ocv_coefficients=[], one_trip=False)
        sub = out / "blocks" / _safe(worst["block_id"])
        sub.mkdir(parents=True, exist_ok=True)
        for e in block_figures(bs, worst["sizing"], sub, dpi):
            figs.append((str(Path("blocks") / _safe(worst["block_id"]) / e.file), f"Least likely block: {e.title}",
                         e.caption))
    bad = [dict(block_id=b["block_id"], p_finish=b["p_finish"], why=json.dumps(b["infeasible_why"]),
                routes=" ".join(b["routes"]), trips=len(b["trips"])) for b in summary["blocks"] if b["p_finish"] < 1.0]
    pd.DataFrame(bad, columns=["block_id", "p_finish", "why", "routes", "trips"]).to_csv(out / "infeasible.csv",
                                                                                       index=False)
    routes = pd.DataFrame([{"route": r["route_short_name"], "direction": r["direction_id"], "trips": r["trips"],
                            "samples ok": f"{r['samples_ok']}/{r['samples']}",
                            **{f"kWh/km {k}": r["energy_per_km_kwh"][k] for k in ("p5", "p50", "p95")},
                            **{f"kWh/trip {k}": r["energy_kwh"][k] for k in ("p5", "p50", "p95")}}
                           for r in summary["routes"]])
    ranked = pd.DataFrame([{"block": b["block_id"], "P(finish)": b["p_finish"], "trips": len(b["trips"]),
                            "km": round(b["distance_km"], 1),
                            "empty km (deadheads, depot)": round(b.get("deadhead_km", 0.0) + b.get("pull_out_km", 0.0)
                                                                 + b.get("pull_in_km", 0.0), 2),
                            "usable kWh needed at 95 %": b["sizing"]["required_usable_kwh"]["0.95"]["new"],
                            "least charger kW at 95 %": b["sizing"]["min_charger_kw"].get("0.95"),
                            "infeasible because": json.dumps(b["infeasible_why"]) if b["infeasible_why"] else ""}
                           for b in summary["blocks"]])
    parts = [f"<h1>Network sweep: {html.escape(str(net_meta.get('feed', '')))}</h1>",
             f"<p>Service day {html.escape(str(net_meta.get('date')))}, {summary['network']['trips']} trips in "
             f"{summary['network']['blocks']} blocks, {summary['network']['samples_per_trip']} samples each; status "
             f"{html.escape(json.dumps(summary['network']['status_counts']))}; elevation "
             f"{html.escape(str(net_meta.get('elevation')))}.</p>"]
    for f, title, cap in figs:
        parts.append(f"<figure><img src='{html.escape(f)}' alt='{html.escape(title)}' style='max-width:100%'>"
                     f"<figcaption><b>{html.escape(title)}.</b> {html.escape(cap)}</figcaption></figure>")
    parts.append("<h2>Routes</h2>" + routes.to_html(index=False, float_format=lambda x: f"{x:.3f}"))
    parts.append("<h2>Blocks, least likely to finish first</h2>"
                 + ranked.to_html(index=False, float_format=lambda x: f"{x:.3f}"))
    (out / "index.html").write_text("<!doctype html><meta charset='utf-8'><title>ebus-mc network report</title>"
                                    + "\n".join(parts))
    return out


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))
