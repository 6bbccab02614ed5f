"""``ebus-mc calibrate-fleet``: a mission log -> a posterior for the bus, written as a calibration folder.

``calibrate_fleet`` reads the log (``fleet_records``), builds the traction emulators on the engine
(``fleet_emulator``; ``build_emulators``: the spec's, and one a network route where ``network`` is given; the
engine runs read from ``design_cache`` where they are cached), samples the posterior with NUTS
(``fleet_posterior``), predicts every mission (the fitted ones, and with ``holdout_after`` the later ones it
did not see) and ``write_folder`` writes:

- ``vehicle.toml``: the whole bus, the free parameters at their posterior medians (each source gives the
  median, the 90 % interval, the missions and the file it came from; every other value is the input file's);
- ``posterior.parquet``: the draws (chain, draw, each free parameter by name and by the vehicle field it
  sets, the residual spread);
- ``noise_spec.toml``: the input spec (``extends``: its route, temperatures, passengers) plus one ``joint``
  factor per free parameter drawing whole rows of ``posterior.parquet``, so the parameters keep their
  posterior correlations. It carries the parameters' uncertainty, not the residual spread (what the
  covariates do not explain has no parameter to act on; ``diagnostics.json`` gives it);
- ``diagnostics.json``: R-hat, ESS, divergences, the emulator's measured error, the prediction checks, the
  excluded records, the run time by stage and the machine's load;
- ``predictive.parquet``: per mission, the measured and the predicted median, 90 % interval and PIT;
- figures: ``marginals.png`` (prior vs posterior), ``pairs.png``, ``predictive_bands.png`` (energy per km by
  temperature band, predicted vs measured), ``pit.png`` (coverage).
"""

from __future__ import annotations

# Lazy imports: start-up time: the engine, pandas, scipy and matplotlib load only when a calibration runs or is drawn

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .fleet_posterior import DRIFT_STEP, FREE, ROUTE_SPREAD, SIGMA, PosteriorError, Prior, route_effect_name

#: Files a calibration folder holds (``is_calibration_folder`` looks for the first two).
FOLDER_FILES = ("diagnostics.json", "posterior.parquet", "vehicle.toml", "noise_spec.toml", "predictive.parquet",
                "marginals.png", "pairs.png", "predictive_bands.png", "pit.png")


def is_calibration_folder(path: str | Path) -> bool:
    p = Path(path)
    return (p / "diagnostics.json").is_file() and (p / "posterior.parquet").is_file()


@dataclasses.dataclass(frozen=True)
class Settings:
    free: tuple[str, ...] | None = None
    chains: int = 4
    warmup: int = 1000
    samples: int = 1000
    n_design: int = 256
    n_test: int = 32
    n_routes: int = 6
    degree: int = 4
    seed: int = 0
    holdout_after: str | None = None
    temperature_range: bool = True      # the HVAC law over each mission's range (fleet_posterior.mission_temperatures)
    network: str | None = None          # a network folder (ebus-mc network import) whose routes give missions
    route_effects: bool = True          # one effect a route on stand-in missions (fleet_posterior.RouteLevels)
    drift: bool = False                 # a level drift over the quarters (fleet_posterior.DriftPeriods)
    design_cache: str | None = None     # folder of cached design runs (fleet_emulator.DesignCache); None: none


def _load() -> tuple[float, float, float]:
    try:
        return os.getloadavg()
    except OSError:  # not every platform has it
        return (math.nan, math.nan, math.nan)


def calibrate_fleet(records, spec, params, out_dir: str | Path, settings: Settings = Settings(), *,
                    vehicle_name: str, base_sources: Mapping[str, str], config=None, log=None,
                    network=None) -> dict[str, Any]:
    """Fit, predict and write the folder; returns diagnostics.json's content. ``records`` a RecordsLog,
    ``network`` a ``networks.Network`` (read from ``settings.network``) whose routes give their records'
    missions."""
    from . import fleet_emulator as FE
    from . import fleet_posterior as FP

    say = log or (lambda msg: None)
    t_start, load_start = time.perf_counter(), _load()
    train, held = (records, None)
    if settings.holdout_after:
        train, held = records.split(settings.holdout_after)
        if train.n < 10 or held.n < 1:
            raise PosteriorError(f"--holdout-after {settings.holdout_after}: {train.n} missions before it and "
                                 f"{held.n} from it on; need >= 10 to fit and >= 1 to predict")
    free = FP.check_free(settings.free, params)
    say(f"records: {records.n} missions used, {len(records.excluded)} left out; fitting on {train.n}"
        + (f", predicting {held.n} from {settings.holdout_after} on" if held is not None else ""))
    emu = build_emulators(records, spec, params, settings, config=config, say=say, network=network)
    t_emu = time.perf_counter()
    if settings.drift and FP.drift_periods(train.frame["start"]) is None:
        say("--drift: the fitted missions lie in one calendar quarter: no level drift is fitted (a walk needs two "
            "quarters or more)")
    say(f"NUTS {settings.chains} chains x ({settings.warmup} + {settings.samples})")
    post = FP.fit(train, emu, params, free=free, chains=settings.chains, warmup=settings.warmup,
                  samples=settings.samples, seed=settings.seed, temperature_range=settings.temperature_range,
                  route_effects=settings.route_effects, drift=settings.drift)
    t_nuts = time.perf_counter()
    pred_train = FP.predictive(post, train.frame, emu, params, seed=settings.seed + 1)
    checks = {"fitted": FP.prediction_check(pred_train, train.frame, "fitted missions")}
    pred_held = None
    if held is not None:
        pred_held = FP.predictive(post, held.frame, emu, params, seed=settings.seed + 2)
        checks["holdout"] = FP.prediction_check(pred_held, held.frame, f"missions from {settings.holdout_after} on")
    t_pred = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    diag = {"vehicle": vehicle_name, "spec": spec.name, "spec_path": spec.path,
            "records": records.summary(), "fitted_missions": train.n,
            "holdout_missions": None if held is None else held.n, "holdout_after": settings.holdout_after,
            "free": list(free), "priors": {k: dataclasses.asdict(v) for k, v in post.priors.items()
                                           if k in free or k == SIGMA
                                           or (k == ROUTE_SPREAD and post.routes is not None)
                                           or (k == DRIFT_STEP and post.drift is not None)},
            "settings": dataclasses.asdict(settings), "emulator": emu.to_dict(),
            "route_missions": _route_missions(records.frame, train.frame, held, emu),
            "temperature": _temperature_summary(records.frame, settings.temperature_range),
            "sampling": post.diagnostics, "prediction": checks, "per_route": _per_route(train.frame, pred_train, post)}
    write_folder(out, post, emu, params, diag, train, held, pred_train, pred_held, spec=spec,
                 vehicle_name=vehicle_name, base_sources=base_sources)
    t_write = time.perf_counter()
    engine_s = emu.default.info["engine_seconds"] + sum(e.info["engine_seconds"] for e in emu.by_route.values())
    diag["seconds"] = {"emulator_engine_runs": engine_s, "emulator_other": (t_emu - t_start) - engine_s,
                       "nuts": t_nuts - t_emu, "prediction": t_pred - t_nuts, "write_and_plots": t_write - t_pred,
                       "total": t_write - t_start}
    diag["machine"] = {"cpu_count": os.cpu_count(), "load_average_start": list(load_start),
                       "load_average_end": list(_load())}
    (out / "diagnostics.json").write_text(json.dumps(diag, indent=2, default=_json) + "\n")
    return diag


def build_emulators(records, spec, params, settings: Settings, *, config=None, say=None, network=None):
    """The spec's emulator and, with a ``network``, one for every route of the records the network has
    (``fleet_emulator.network_route_missions``), each read from ``settings.design_cache`` where it is cached."""
    from . import fleet_emulator as FE

    say = say or (lambda msg: None)
    cache = FE.DesignCache(settings.design_cache, log=say) if settings.design_cache else None
    kw = dict(n_design=settings.n_design, n_test=settings.n_test, n_routes=settings.n_routes, degree=settings.degree,
              seed=settings.seed, config=config, cache=cache)

    def built(label, emu):
        c = emu.info["cache"]
        say(f"emulator ({label}): {emu.info['design_points']} + {emu.test['points']} design points x "
            f"{emu.info['route_missions']} missions, "
            + (f"read from the cache {c['folder']}" if c and c["hit"] else
               f"{emu.info['engine_runs']} engine runs in {emu.info['engine_seconds']:.0f} s")
            + f"; held-out error max {100 * emu.test['max_abs_rel_error']:.2f} %, rms "
            f"{100 * emu.test['rms_rel_error']:.2f} %")
        return emu

    by_route = {}
    if settings.network and network is None:
        raise PosteriorError(f"network {settings.network}: named in the settings but not given (read it with "
                             "networks.load_network and pass it as network=)")
    if network is not None:
        trips = network.trips
        names = set(trips["route_short_name"].astype(str)) | set(trips["route_id"].astype(str))
        for route in sorted(set(records.frame["route"]) & names):
            missions = FE.network_route_missions(network, route, spec, params, n_routes=settings.n_routes,
                                                 seed=settings.seed)
            by_route[route] = built(f"network route {route}", FE.build_emulator(spec, params, missions=missions,
                                                                                **kw))
        if not by_route:
            say(f"network {settings.network or network.meta.get('folder', '')}: none of its routes is a route of "
                "the records; every mission runs on the spec's missions")
    default = built(f"spec {spec.name}", FE.build_emulator(spec, params, **kw))
    return FE.RouteEmulators(default=default, by_route=by_route)


def _route_missions(frame, train_frame, held, emu) -> dict[str, Any]:
    """Which records ran on which missions, per route (all records, fitted, held out)."""
    out = {"by_route": emu.sources(frame["route"]),
           "network_routes": sorted(emu.by_route), "fitted": emu.sources(train_frame["route"])}
    if held is not None:
        out["holdout"] = emu.sources(held.frame["route"])
    out["records_on_network_missions"] = int(sum(v["records"] for v in out["by_route"].values()
                                                 if v["missions"] == "network"))
    return out


def _temperature_summary(frame, temperature_range: bool) -> dict[str, Any]:
    has = (frame["ambient_min_c"].notna() & frame["ambient_max_c"].notna()
           & (frame["ambient_max_c"] > frame["ambient_min_c"])).to_numpy()
    width = (frame["ambient_max_c"] - frame["ambient_min_c"]).to_numpy(float)[has]
    return {"range_used": bool(temperature_range), "records_with_range": int(has.sum()),
            "records_at_mean": int(len(frame) - (has.sum() if temperature_range else 0)),
            "median_range_k": float(np.median(width)) if width.size else None,
            "assumption": ("over a mission the ambient temperature follows the maximum-entropy density on the "
                           "record's [min, max] with the record's mean (proportional to exp(kappa T)); the HVAC "
                           "law is averaged over its quantiles (fleet_posterior.mission_temperatures)")
            if temperature_range else "the HVAC law at the mission-mean temperature"}


def _json(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _per_route(frame, pred, post=None) -> list[dict[str, Any]]:
    """Per route of the fitted missions: measured and predicted median, coverage, and the route's effect
    (``route_effect``: its posterior median on the log scale; ``anchored`` a route on its own network trips,
    ``new`` one without an effect of its own)."""
    rows = []
    levels = getattr(post, "routes", None)
    for route, idx in frame.groupby("route").indices.items():
        obs = pred["observed"][idx]
        row = {"route": str(route), "missions": int(len(idx)), "measured_median": float(np.median(obs)),
               "predicted_median": float(np.median(pred["draws"][:, idx])),
               "coverage_90": float(np.mean((obs >= pred["p5"][idx]) & (obs <= pred["p95"][idx])))}
        if levels is not None:
            col = route_effect_name(str(route))
            row["route_effect"] = (float(np.median(post.draws[col])) if col in post.draws else
                                   "anchored" if str(route) in levels.anchored else "new")
        rows.append(row)
    return sorted(rows, key=lambda r: -r["missions"])


def draws_table(post, params):
    """The posterior draws with a column per vehicle field the free parameters set (``posterior.parquet``)."""
    from .fleet_emulator import gear_efficiency

    d = post.draws.copy()
    eta = float(np.asarray(params.vehicle.gear_efficiency))
    for name in post.free:
        d[FREE[name]] = gear_efficiency(d[name], eta) if name == "drivetrain_loss_scale" else d[name]
    return d


def write_folder(out: Path, post, emu, params, diag, train, held, pred_train, pred_held, *, spec,
                 vehicle_name: str, base_sources: Mapping[str, str]) -> None:
    import pandas as pd

    from ..params import FIELDS, to_flat_dict, write_vehicle

    draws = draws_table(post, params)
    draws.to_parquet(out / "posterior.parquet", index=False)
    log = Path(train.path).name
    first, last = train.frame["start"].min(), train.frame["start"].max()
    what = f"{train.n} missions of {log} ({first:%Y-%m-%d} to {last:%Y-%m-%d})"
    values = to_flat_dict(params)
    sources = dict(base_sources)
    for name in post.free:
        path = FIELDS_OF.get(name, (FREE[name],))
        x = draws[FREE[name]].to_numpy()
        med, lo, hi = (float(np.quantile(x, q)) for q in (0.5, 0.05, 0.95))
        for field in path:
            values[field] = med
            sources[field] = (f"posterior median of ebus-mc calibrate-fleet on {what}, spec {spec.name}: {med:.6g} "
                              f"(90 % interval {lo:.6g} to {hi:.6g} {FIELDS[field].unit}; "
                              f"posterior.parquet); prior: {post.priors[name].why}. Was: "
                              f"{base_sources.get(field, '')}")
    header = (f"{vehicle_name}, calibrated with ebus-mc calibrate-fleet on {what}.\n"
              f"Free: {', '.join(post.free)} (posterior medians); every other value is {vehicle_name}'s.")
    write_vehicle(out / "vehicle.toml", values, sources,
                  meta={"name": f"{vehicle_name}-fleet", "description": f"{vehicle_name} fitted to {what}"},
                  header=header)
    _write_spec(out / "noise_spec.toml", post, spec, vehicle_name, what)
    frames = [_pred_frame(train.frame, pred_train, "fitted")]
    if held is not None:
        frames.append(_pred_frame(held.frame, pred_held, "holdout"))
    pd.concat(frames, ignore_index=True).to_parquet(out / "predictive.parquet", index=False)
    _figures(out, post, draws, diag, train.frame, pred_train, None if held is None else held.frame, pred_held)


#: Free parameters that set more than one field: the auxiliary load is both the flat trace and the floor
#: (the vehicle files' base load is the load without heating or cooling).
FIELDS_OF = {"aux_base_w": ("auxiliary.constant_power_w", "auxiliary.base_power_w")}


def _pred_frame(frame, pred, label):
    import pandas as pd

    return pd.DataFrame({"row": frame["row"].to_numpy(), "set": label, "start": frame["start"].to_numpy(),
                         "route": frame["route"].to_numpy(), "ambient_c": frame["ambient_c"].to_numpy(),
                         "measured_kwh_per_km": pred["observed"], "predicted_median": pred["median"],
                         "predicted_p5": pred["p5"], "predicted_p95": pred["p95"], "pit": pred["pit"]})


def _spec_reference(spec) -> str:
    from ..noise.spec import SpecError, resolve_spec

    try:
        if Path(resolve_spec(spec.name)).resolve() == Path(spec.path).resolve():
            return spec.name
    except SpecError:
        pass
    return str(Path(spec.path).resolve())


def _write_spec(path: Path, post, spec, vehicle_name: str, what: str) -> None:
    from ..noise.spec import load_spec
    from ..params import FIELDS

    lines = [f"# {vehicle_name} after ebus-mc calibrate-fleet on {what}: the route, temperatures and passengers of",
             f"# spec '{spec.name}' (extends) with the free parameters drawn jointly from the posterior: each sample",
             "# takes one whole row of posterior.parquet, so the parameters keep their posterior correlations.",
             "# The mission-to-mission residual spread (diagnostics.json) is not a parameter and is not in here.",
             "", "[meta]", f'name = "{vehicle_name}-fleet"',
             f'description = "{spec.name} with the posterior of {vehicle_name} ({what})"',
             f"extends = {json.dumps(_spec_reference(spec))}"]
    taken = {f.target for f in spec.factors}
    for name in post.free:
        field = FREE[name]
        if field in taken:
            raise PosteriorError(f"spec '{spec.name}' already varies {field}; the posterior cannot be added to it")
        unit = FIELDS[field].unit
        lines += ["", f"[factors.posterior_{name}]", 'kind = "tolerance"', f'target = "{field}"', 'mode = "absolute"',
                  'distribution = "joint"', 'file = "posterior.parquet"', f'column = "{field}"', 'group = "posterior"',
                  f'unit = "{unit}"', f'why = "posterior draws of ebus-mc calibrate-fleet on {what}"']
    path.write_text("\n".join(lines) + "\n")
    try:
        load_spec(path)
    except Exception as e:  # a spec this module cannot write is a bug here, not the user's input
        raise PosteriorError(f"{path}: the written noise spec does not load: {e}") from None


# ---------------------------------------------------------------------------
# Figures (data in, the Axes out)
# ---------------------------------------------------------------------------

def prior_draws(prior: Prior, n: int, seed: int = 0) -> np.ndarray:
    """n draws of a prior (the truncated lognormal or the half-normal), for the marginals figure."""
    from scipy import stats

    rng = np.random.default_rng(seed)
    if prior.half_normal_scale is not None:
        return np.abs(rng.normal(0.0, prior.half_normal_scale, n))
    mu, s = math.log(prior.median), prior.sigma_log
    a = -np.inf if prior.lower is None else (math.log(prior.lower) - mu) / s
    b = np.inf if prior.upper is None else (math.log(prior.upper) - mu) / s
    return np.exp(stats.truncnorm.rvs(a, b, loc=mu, scale=s, size=n, random_state=rng))


def plot_marginal(prior_x, post_x, name: str, unit: str, ax=None):
    from .._axes import axes_or_new

    ax = axes_or_new(ax)
    lo, hi = np.quantile(np.concatenate([prior_x, post_x]), [0.005, 0.995])
    bins = np.linspace(lo, hi, 60)
    ax.hist(prior_x, bins=bins, density=True, color="0.7", label="prior")
    ax.hist(post_x, bins=bins, density=True, color="tab:red", alpha=0.7, label="posterior")
    ax.set_xlabel(f"{name} ({unit})")
    ax.set_yticks([])
    ax.legend(fontsize=7)
    return ax


def plot_bands(check: Mapping[str, Any], ax=None, label: str = ""):
    """Measured and predicted median energy per km by temperature band (a check of ``prediction_check``)."""
    from .._axes import axes_or_new

    ax = axes_or_new(ax)
    bands = check["bands"]
    x = np.arange(len(bands))
    meas = np.array([np.nan if b["measured_median"] is None else b["measured_median"] for b in bands])
    pred = np.array([np.nan if b["predicted_median"] is None else b["predicted_median"] for b in bands])
    ax.fill_between(x, meas * 0.95, meas * 1.05, color="0.85", label="measured +- 5 %")
    ax.plot(x, meas, "o-", color="k", label="measured median")
    ax.plot(x, pred, "s--", color="tab:red", label="predicted median")
    ax.set_xticks(x, [f"{b['band']}\n{b['missions']}" for b in bands], fontsize=7)
    ax.set_xlabel("mission-mean ambient temperature (missions)")
    ax.set_ylabel("energy per km (kWh/km)")
    ax.set_title(f"{label}: median {100 * check['median_rel_diff']:+.1f} %, 90 % coverage "
                 f"{100 * check['coverage_90']:.0f} %", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def plot_pit(pit, ax=None, label: str = ""):
    """Histogram of the probability integral transform (uniform when the predictive spread is right)."""
    from .._axes import axes_or_new

    ax = axes_or_new(ax)
    pit = np.asarray(pit, float)
    ax.hist(pit, bins=10, range=(0, 1), density=True, color="tab:blue", alpha=0.7, label=f"{label} (n = {pit.size})")
    ax.axhline(1.0, color="k", ls="--", label="calibrated (uniform)")
    ax.set_xlim(0, 1)
    ax.set_xlabel("PIT: share of predictive draws below the measured energy per km")
    ax.set_ylabel("density")
    ax.legend(fontsize=7)
    return ax


def _figures(out: Path, post, draws, diag, train_frame, pred_train, held_frame, pred_held) -> None:
    from matplotlib.figure import Figure  # Agg canvases, no pyplot state (as the report)

    from ..params import FIELDS

    def subplots(rows, cols, figsize, **kw):
        fig = Figure(figsize=figsize)
        return fig, fig.subplots(rows, cols, **kw)

    names = (list(post.free) + [SIGMA] + ([ROUTE_SPREAD] if post.routes is not None else [])
             + ([DRIFT_STEP] if post.drift is not None else []))
    units = {n: (FIELDS[FREE[n]].unit if n != "drivetrain_loss_scale" and n in FREE else "-") for n in names}
    cols = 3
    fig, axes = subplots(math.ceil(len(names) / cols), cols, figsize=(11, 3 * math.ceil(len(names) / cols)))
    for ax, n in zip(np.ravel(axes), names):
        plot_marginal(prior_draws(post.priors[n], 20000), draws[n].to_numpy(), n, units[n], ax=ax)
    for ax in np.ravel(axes)[len(names):]:
        ax.axis("off")
    fig.suptitle("prior (grey) and posterior (red) of each free parameter")
    fig.tight_layout()
    fig.savefig(out / "marginals.png", dpi=110)

    k = len(names)
    thin = draws.iloc[np.linspace(0, len(draws) - 1, min(1500, len(draws))).astype(int)]
    fig, axes = subplots(k, k, figsize=(2.2 * k, 2.2 * k), squeeze=False)
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            ax = axes[i, j]
            if i == j:
                ax.hist(thin[a], bins=30, color="tab:red", alpha=0.7)
            elif i > j:
                ax.plot(thin[b], thin[a], ".", ms=1.5, color="tab:red", alpha=0.4)
            else:
                r = np.corrcoef(draws[a], draws[b])[0, 1]
                ax.text(0.5, 0.5, f"r = {r:+.2f}", ha="center", va="center", transform=ax.transAxes)
                ax.set_xticks([]), ax.set_yticks([])
            if i == k - 1:
                ax.set_xlabel(b, fontsize=7)
            if j == 0 and i > 0:
                ax.set_ylabel(a, fontsize=7)
            ax.tick_params(labelsize=6)
    fig.suptitle("posterior pairs (lower), correlations (upper)")
    fig.tight_layout()
    fig.savefig(out / "pairs.png", dpi=100)

    checks = diag["prediction"]
    panels = [("fitted", "fitted missions")] + ([("holdout", checks["holdout"]["set"])] if "holdout" in checks else [])
    fig, axes = subplots(1, len(panels), figsize=(6 * len(panels), 4.2), squeeze=False)
    for ax, (key, label) in zip(axes[0], panels):
        plot_bands(checks[key], ax=ax, label=label)
    fig.tight_layout()
    fig.savefig(out / "predictive_bands.png", dpi=110)

    fig, axes = subplots(1, len(panels), figsize=(6 * len(panels), 4), squeeze=False)
    for ax, (key, label) in zip(axes[0], panels):
        pit = pred_train["pit"] if key == "fitted" else pred_held["pit"]
        plot_pit(pit, ax=ax, label=label)
        ax.set_title(f"{label}: 90 % interval covers {100 * checks[key]['coverage_90']:.0f} %", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "pit.png", dpi=110)

    if post.drift is not None:
        fig, ax = subplots(1, 1, figsize=(8, 3.6))
        plot_drift(post, held_frame, ax=ax)
        fig.tight_layout()
        fig.savefig(out / "drift.png", dpi=110)


def plot_drift(post, later=None, *, ax=None):
    """The drift's level by quarter (posterior median and 90 % band, per cent of energy per km) over the fitted
    quarters and, for the missions of ``later`` (a holdout), the walk going on from the last level."""
    from .._axes import axes_or_new
    from .fleet_posterior import level_draws, level_name, quarter_index

    ax = axes_or_new(ax)
    per = post.drift
    q = np.arange(per.first, per.last + 1)
    lv = np.stack([post.draws[level_name(int(k))].to_numpy() for k in q], axis=1)
    pct = lambda x: 100.0 * (np.exp(x) - 1.0)   # noqa: E731  log level -> per cent
    ax.fill_between(q, pct(np.quantile(lv, 0.05, axis=0)), pct(np.quantile(lv, 0.95, axis=0)), color="tab:red",
                    alpha=0.25, label="fitted quarters: 90 % interval")
    ax.plot(q, pct(np.median(lv, axis=0)), "o-", color="tab:red", label="median")
    if later is not None and len(later):
        qa = quarter_index(later["start"])
        ahead = qa > per.last
        if ahead.any():
            d = level_draws(post, later[ahead], np.arange(len(post.draws)), np.random.default_rng(0))
            qs = np.unique(qa[ahead])
            cols = [np.flatnonzero(qa[ahead] == k)[0] for k in qs]
            ax.fill_between(qs, pct(np.quantile(d[:, cols], 0.05, axis=0)), pct(np.quantile(d[:, cols], 0.95, axis=0)),
                            color="tab:grey", alpha=0.3, label="predicted quarters: the walk going on")
            ax.plot(qs, pct(np.median(d[:, cols], axis=0)), "--", color="tab:grey")
    ticks = np.arange(q.min(), max(q.max(), ax.get_xlim()[1]) + 1)
    ax.set_xticks(ticks[::max(1, len(ticks) // 12)])
    ax.set_xticklabels([level_name(int(k))[6:-1] for k in ticks[::max(1, len(ticks) // 12)]], fontsize=7)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("level drift (% of energy per km)")
    ax.legend(fontsize=7)
    return ax


__all__ = ["FOLDER_FILES", "Settings", "calibrate_fleet", "draws_table", "is_calibration_folder", "plot_bands",
           "plot_drift",
           "plot_marginal", "plot_pit", "prior_draws", "write_folder"]
