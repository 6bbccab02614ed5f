"""An emulator of the bus model's traction energy per km, for a fleet calibration's likelihood.

A mission's simulated DC-link energy per km is split into two parts:

- **auxiliaries**, computed exactly: the model's own auxiliary law (``physics.auxiliary.aux_power`` with
  ``hvac_offset`` at the mission-mean ambient temperature, the flat ``constant_power_w`` trace, as in every
  run without an aux trace) times the mission's measured hours per km. It is linear in the auxiliary base load
  and the heating and cooling demand per kelvin, so it needs no emulation;
- **traction** (DC-link energy minus auxiliaries, per km), which needs the whole dynamic model: it is run by
  the real engine (``engine.evaluate``) on a design and emulated between the design points.

The design: ``n_design`` points of a scrambled Sobol' sequence over the box ``BOX`` of the four inputs the
traction depends on here (rolling resistance, the drivetrain loss scale ``s`` that sets the gear efficiency
``1 - s (1 - eta_file)``, passengers on board, ambient temperature through the air density), each point run
on the same ``n_routes`` route missions synthesized from the spec's stochastic mission factors (a Latin
hypercube over them; common random numbers: the design points differ only in the four inputs, so the
emulated surface is smooth). The response
is the traction per km over those missions. The surrogate is a polynomial of total degree ``degree``
(default 3) in the inputs scaled to [-1, 1] (``s`` on a log scale), fitted by least squares.

Its error is measured, not assumed: ``n_test`` further points (another Sobol' seed) run through the engine and
are compared with the surrogate (``Emulator.test``: max and RMS relative error). Runs whose status is not
``ok`` are counted and left out of the fit; more than 5 % of them is an error.

A network route's records (``RouteEmulators``) get their own emulator, the same design run on the route's
schedule-made trips (``network_route_missions``) instead of the spec's missions. The response of a design
point is its route missions' traction energy over their distance.

The engine runs of a design can be cached (``DesignCache``): a checksummed file keyed by the sha256 of
everything they depend on (``design_key``: the vehicle, the design spec, each route mission's cycle, the design
points, the settings and the model's code); a damaged file is run again, never read.

The mission-to-mission spread of the model's routes (stops, dwell, traffic drawn by the spec) is not in the
emulated mean; the design's spread between its route missions is reported (``route_cv``), and in the
calibration it is part of the residual spread.
"""

from __future__ import annotations

# Lazy imports: start-up time: JAX, pandas, the noise specs and the engine load only when an emulator is used

import dataclasses
import hashlib
import itertools
import time
from typing import Any

import numpy as np

#: The emulator's inputs: name -> (lower, upper, log scale, unit). The box covers the priors' bulk and every
#: mission of a fleet log (passengers 0-45 on a 19 m bus, -10 to 40 C).
BOX: dict[str, tuple[float, float, bool, str]] = {
    "rolling_resistance": (0.003, 0.020, False, "-"),
    "drivetrain_loss_scale": (0.25, 4.0, True, "-"),
    "passengers": (0.0, 45.0, False, "-"),
    "ambient_c": (-10.0, 40.0, False, "degC"),
}

#: Parameter targets of the emulator's inputs in the engine (drivetrain_loss_scale acts through the gear
#: efficiency; see ``gear_efficiency``).
TARGETS = {"rolling_resistance": "vehicle.rolling_resistance", "drivetrain_loss_scale": "vehicle.gear_efficiency",
           "passengers": "vehicle.passengers", "ambient_c": "environment.ambient_temperature_c"}

#: Largest share of flagged design runs that still gives an emulator.
MAX_FLAGGED_SHARE = 0.05


class EmulatorError(ValueError):
    """An emulator cannot be built (a spec without missions, too many flagged runs, a bad design size)."""


def gear_efficiency(scale, file_efficiency: float):
    """The gear efficiency of a drivetrain loss scale: 1 - scale (1 - file value) (both power directions)."""
    return 1.0 - scale * (1.0 - file_efficiency)


def _scaled(x: np.ndarray) -> np.ndarray:
    """(n, 4) inputs in BOX order -> [-1, 1] coordinates (log for the log-scaled ones)."""
    import jax.numpy as jnp

    cols = []
    for j, (lo, hi, log, _) in enumerate(BOX.values()):
        v = x[..., j]
        if log:
            v, lo, hi = jnp.log(v), np.log(lo), np.log(hi)
        cols.append(2.0 * (v - lo) / (hi - lo) - 1.0)
    return jnp.stack(cols, axis=-1)


def exponents(degree: int, d: int = len(BOX)) -> np.ndarray:
    """Monomial exponents of total degree <= degree in d variables, (m, d)."""
    return np.array([e for e in itertools.product(range(degree + 1), repeat=d) if sum(e) <= degree], dtype=int)


def theta_scaled(rolling_resistance, drivetrain_loss_scale):
    """The two parameter inputs in the emulator's [-1, 1] coordinates (JAX)."""
    import jax.numpy as jnp

    (lo0, hi0, _, _), (lo1, hi1, _, _) = BOX["rolling_resistance"], BOX["drivetrain_loss_scale"]
    return (2.0 * (rolling_resistance - lo0) / (hi0 - lo0) - 1.0,
            2.0 * (jnp.log(drivetrain_loss_scale) - np.log(lo1)) / (np.log(hi1) - np.log(lo1)) - 1.0)


def _features(z, powers):
    import jax.numpy as jnp

    return jnp.prod(z[..., None, :] ** powers, axis=-1)


@dataclasses.dataclass(frozen=True)
class Emulator:
    """Traction DC-link energy per km (kWh/km) as a polynomial of the BOX inputs; ``predict`` is JAX."""

    powers: np.ndarray
    coef: np.ndarray
    gear_efficiency_file: float
    design: Any              # DataFrame: the inputs, the response, per design point (train and test)
    test: dict[str, float]   # held-out error against the engine
    info: dict[str, Any]     # sizes, route missions, run time, flagged runs

    def predict(self, x):
        """(n, 4) inputs (BOX order) -> traction kWh/km (differentiable)."""
        import jax.numpy as jnp

        return _features(_scaled(jnp.asarray(x)), self.powers) @ jnp.asarray(self.coef)

    @property
    def theta_powers(self) -> np.ndarray:
        """(a, 2) powers of the two parameter inputs in ``at_covariates``' b (the same for every degree-d
        emulator)."""
        return np.unique(self.powers[:, :2], axis=0)

    def at_covariates(self, passengers, ambient_c, routes=None) -> tuple[np.ndarray, np.ndarray]:
        """The polynomial with the covariates (passengers, ambient) of n missions put in: (powers (a, 2) of the
        two parameter inputs, b (a, n)) with traction_i = sum_a f_r'^p_a0 s'^p_a1 b[a, i] (primes: scaled).
        A likelihood then costs a x n operations instead of the whole polynomial per mission. ``routes`` is
        not used (one emulator for every route; ``RouteEmulators`` picks one per route)."""
        x = np.stack([np.full(np.shape(passengers), BOX["rolling_resistance"][0]),
                      np.full(np.shape(passengers), 1.0), np.asarray(passengers, float),
                      np.asarray(ambient_c, float)], axis=-1)
        zc = np.asarray(_scaled(x), float)[:, 2:]
        theta_powers, which = np.unique(self.powers[:, :2], axis=0, return_inverse=True)
        b = np.zeros((len(theta_powers), zc.shape[0]))
        for m, (e, c) in enumerate(zip(self.powers, self.coef)):
            b[which[m]] += c * np.prod(zc ** e[2:], axis=1)
        return theta_powers, b

    def to_dict(self) -> dict[str, Any]:
        return {"inputs": {k: {"lower": v[0], "upper": v[1], "log_scale": v[2], "unit": v[3]} for k, v in BOX.items()},
                "degree": int(self.powers.sum(axis=1).max()), "terms": int(len(self.coef)),
                "gear_efficiency_file": self.gear_efficiency_file, "test": self.test, **self.info}


def fit_polynomial(x: np.ndarray, y: np.ndarray, degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares polynomial of total degree ``degree`` in the scaled inputs: (powers, coef)."""
    powers = exponents(degree)
    if len(y) < len(powers):
        raise EmulatorError(f"emulator: {len(y)} design points cannot fit {len(powers)} terms of a degree-{degree} "
                            "polynomial; use more design points or a lower degree")
    a = np.asarray(_features(_scaled(np.asarray(x, float)), powers), float)
    coef, *_ = np.linalg.lstsq(a, np.asarray(y, float), rcond=None)
    return powers, coef


def design_points(n: int, seed: int) -> np.ndarray:
    """n Sobol' points in BOX (n, 4), log-uniform for the log-scaled inputs."""
    from ..noise.samplers import sample_unit

    u = sample_unit(len(BOX), n, "sobol", seed=seed)
    cols = []
    for j, (lo, hi, log, _) in enumerate(BOX.values()):
        cols.append(np.exp(np.log(lo) + u[:, j] * (np.log(hi) - np.log(lo))) if log else lo + u[:, j] * (hi - lo))
    return np.stack(cols, axis=1)


def design_spec(spec, own_missions: bool = True):
    """The spec's route (its ``[mission]`` table and mission factors) with the four BOX inputs as factors; with
    ``own_missions`` False only the BOX inputs (a network route's missions are given to the engine)."""
    from ..noise import distributions as D
    from ..noise.spec import Factor, Spec

    if own_missions and not spec.has_mission:
        raise EmulatorError(f"spec '{spec.name}': has no stochastic missions ([mission] table or mission factors); "
                            "a fleet calibration runs the model on the spec's route missions")
    own = tuple(Factor(name=f"emulator_{k}", kind="tolerance", target=TARGETS[k], mode="absolute",
                       dist=D.Uniform(0.0, 1.0), unit="", why="emulator design input")
                for k in BOX)
    return Spec(name=f"{spec.name} (emulator design)", description=spec.description,
                factors=own + (tuple(spec.mission_factors) if own_missions else ()), path=spec.path,
                files=spec.files, mission_base=spec.mission_base if own_missions else ())


@dataclasses.dataclass(frozen=True)
class RouteMissions:
    """The missions a design runs on: the spec's (``cycles`` None: synthesized by the engine from the spec's
    mission factors) or a network route's schedule-made trips (``cycles``)."""

    source: str                       # "spec" or "network"
    cycles: tuple | None = None
    info: dict = dataclasses.field(default_factory=dict)

    @property
    def count(self) -> int | None:
        return None if self.cycles is None else len(self.cycles)


def network_route_missions(net, route: str, spec, params, *, n_routes: int, seed: int) -> RouteMissions:
    """A network route's trips as schedule-made missions (``networks.missions.schedule_mission``), driven in the
    spec's style as a network sweep drives them (``networks.sweep.network_spec``; the spec's
    ``speed_limit_kmh`` is the road limit; mission seeds ``networks.sweep.mission_seed``). The spec's
    driving-style factors (``networks.style.style_factors``) vary the driver from mission to mission as the
    spec's mission factors vary the spec's route missions (``_route_table``: a Latin hypercube over them, one
    row a mission); its route factors are not used (the timetable gives them). A spec without style factors
    drives every mission in the one style. A drawn style that cannot drive is an ``EmulatorError``.

    ``route`` matches a trip's ``route_short_name`` or ``route_id``. A logged mission leaves its depot and
    comes back, so it drives the route's directions about equally often (uphill and downhill cancel): each
    direction gets the same number of missions, ceil(``n_routes`` / directions), its trips in order of
    departure, spread evenly where it has more, each again with the next seed where it has fewer."""
    from ..cycles.synth.factors import MissionFactorError
    from ..networks.missions import schedule_mission
    from ..networks.style import style_spec, style_values
    from ..networks.sweep import mission_seed, network_spec, spec_schedule
    from ..networks.tables import NetworkError

    trips = net.trips
    mine = trips[(trips["route_short_name"].astype(str) == route) | (trips["route_id"].astype(str) == route)]
    if mine.empty:
        raise EmulatorError(f"network: no trip of route {route!r}")
    mine = mine.sort_values(["direction_id", "start_s", "trip_id"])
    groups = [g["trip_id"].tolist() for _, g in mine.groupby("direction_id", sort=True)]
    per = -(-n_routes // len(groups))
    chosen: list[tuple[str, int]] = []          # (trip, variant)
    for ids in groups:
        if len(ids) >= per:
            pick = np.rint(np.linspace(0, len(ids) - 1, per)).astype(int)
            chosen += [(ids[int(k)], 0) for k in pick]
        else:
            chosen += [(ids[k % len(ids)], k // len(ids)) for k in range(per)]
    _, style, _ = network_spec(spec)
    sspec = style_spec(spec)
    if sspec is None:
        styles, drawn = [style] * len(chosen), None
    else:   # the drivers of the route missions: a Latin hypercube over the style factors, as the spec's routes
        drawn = _route_table(sspec, len(chosen), seed)
        styles = style_values(sspec, drawn, style)
    sch = spec_schedule(spec)  # as run_network: the spec's road limit and [schedule] table
    index = {tid: k for k, tid in enumerate(trips["trip_id"])}
    cycles = []
    for (tid, v), st in zip(chosen, styles):
        try:
            if isinstance(st, str):
                raise MissionFactorError(st)
            cycles.append(schedule_mission(net, tid, st, mission_seed(seed, index[tid], v), sch, params=params))
        except (MissionFactorError, NetworkError) as e:
            raise EmulatorError(f"network route {route!r}: trip {tid}: no mission can be made "
                                f"({str(e).splitlines()[0]})") from None
    ids = [t for t, _ in chosen]
    variants = 1 + max(v for _, v in chosen)
    info = {"route": route, "trips": ids, "seed_variants": [v for _, v in chosen], "directions": len(groups),
            "variants": variants, "missions": len(cycles),
            "distance_km": float(sum(c.distance_m for c in cycles) / 1000.0),
            "duration_s": float(sum(c.duration_s for c in cycles)), "network": net.meta.get("folder")}
    if drawn is not None:   # (without style factors: the info as before they were drawn)
        info["style_factors"] = {f.name: drawn[f.name].round(6).tolist() for f in sspec.factors}
    return RouteMissions(source="network", cycles=tuple(cycles), info=info)


def _route_table(spec, n_routes: int, seed: int):
    """The spec's mission factors of the ``n_routes`` route missions (a Latin hypercube; the centre for one)."""
    import pandas as pd

    from ..noise.samplers import sample_unit

    mf = spec.mission_factors
    if not mf:
        return pd.DataFrame(index=range(n_routes))
    u = sample_unit(len(mf), n_routes, "lhs", seed=seed + 7919) if n_routes > 1 else np.full((1, len(mf)), 0.5)
    return pd.DataFrame({f.name: f.ppf(u[:, j]) for j, f in enumerate(mf)})


def run_design(points: np.ndarray, spec, params, *, n_routes: int, seed: int, config=None,
               missions: RouteMissions | None = None):
    """Run every design point on the same route missions (the spec's ``n_routes``, or ``missions``' cycles):
    (per-run DataFrame, seconds)."""
    from ..runs import engine

    given = missions is not None and missions.cycles is not None
    dspec = design_spec(spec, own_missions=not given)
    eta = float(np.asarray(params.vehicle.gear_efficiency))
    m = len(missions.cycles) if given else n_routes
    n = len(points)
    rows = {}
    for j, k in enumerate(BOX):
        v = np.repeat(points[:, j], m)
        rows[f"emulator_{k}"] = gear_efficiency(v, eta) if k == "drivetrain_loss_scale" else v
    if not given:
        routes = _route_table(spec, n_routes, seed)
        for f in spec.mission_factors:
            rows[f.name] = np.tile(routes[f.name].to_numpy(float), n)
    import pandas as pd

    table = pd.DataFrame(rows)
    table.insert(0, "sample", np.tile(np.arange(m), n))  # route k has the same cycle seed at every point
    t0 = time.perf_counter()
    out = engine.evaluate(dspec, table, cycle=None, params=params, config=config, seed=seed,
                          cycles=[missions.cycles[k] for k in table["sample"]] if given else None)
    seconds = time.perf_counter() - t0
    out["point"] = np.repeat(np.arange(n), m)
    out["traction_kwh_per_km"] = out["energy_per_km_kwh"] - out["aux_energy_kwh"] / out["distance_km"]
    return out, seconds


def _mean_response(runs, points: np.ndarray):
    """Per design point: traction per km over its route runs, all ok (their traction energy over their
    distance, as a mission's energy per km is its energy over its distance); (x, y, route_cv)."""
    ok = runs["status"].to_numpy() == "ok"
    y, keep, cv = [], [], []
    for i in range(len(points)):
        sel = (runs["point"].to_numpy() == i)
        if not sel.any() or not ok[sel].all():
            continue
        v = runs.loc[sel, "traction_kwh_per_km"].to_numpy(float)
        km = runs.loc[sel, "distance_km"].to_numpy(float)
        keep.append(i)
        y.append(float(np.sum(v * km) / np.sum(km)))
        cv.append(v.std(ddof=1) / v.mean() if v.size > 1 else np.nan)
    return points[keep], np.array(y), np.array(cv)


# ---------------------------------------------------------------------------
# The cache of engine runs
# ---------------------------------------------------------------------------

#: Bumped when what a cached design holds changes.
DESIGN_CACHE_VERSION = 1


class DesignCache:
    """The engine runs of emulator designs, in ``directory`` (one checksummed ``runs.store.ChunkStore`` folder
    a design, named by the key's first 16 hex digits): a design whose key matches and whose file passes its
    checksum and row count is read, not run; a damaged or missing one is run again (with a note) and
    replaced. The key (``design_key``) hashes everything the runs depend on."""

    def __init__(self, directory, log=None):
        from pathlib import Path

        self.dir = Path(directory)
        self.log = log or (lambda msg: None)

    def runs(self, key: str, rows: int, compute):
        """(runs DataFrame, engine seconds, hit): the cached runs of ``key`` or ``compute()``'s, then stored."""
        from ..runs.store import ChunkStore

        store = ChunkStore(self.dir / f"design-{key[:16]}", key, log=self.log)
        if store.verified(0, rows=rows):
            try:
                df = store.read(0)
                if len(df) == rows and {"point", "status", "traction_kwh_per_km"} <= set(df.columns):
                    return df, 0.0, True
                self.log(f"{store.path(0)}: not a design's runs: recomputing it")
            except Exception as e:  # a file that passes its checksum but does not read is damaged all the same
                self.log(f"{store.path(0)}: unreadable ({str(e).splitlines()[0][:100]}): recomputing it")
        df, seconds = compute()
        store.write(0, df)
        return df, seconds, False


def design_key(points: np.ndarray, spec, params, *, n_routes: int, seed: int, config,
               missions: RouteMissions | None) -> str:
    """sha256 of what a design's engine runs depend on: the vehicle, the design spec (factors, files' sha256,
    route), the route missions (each cycle's sha256: the spec's synthesized ones or the network's), the design
    points (size, seed, box), the route-mission count and seed, the simulation settings and the model's code
    (``runs.results.model_fingerprint``)."""
    from ..noise.apply import mission_cycles
    from ..params import to_flat_dict
    from ..runs.results import cycle_hash, model_fingerprint
    from ..runs.store import settings_hash

    given = missions is not None and missions.cycles is not None
    dspec = design_spec(spec, own_missions=not given)
    if given:
        cycles = missions.cycles
    else:
        table = _route_table(spec, n_routes, seed)
        table.insert(0, "sample", np.arange(n_routes))
        for k in BOX:
            table[f"emulator_{k}"] = 0.5
        cycles = mission_cycles(table, dspec, base_seed=seed)
    cfg = {k: getattr(config, k, None) for k in ("dt", "integrator", "trace_dt")} if config is not None else None
    return settings_hash({
        "version": DESIGN_CACHE_VERSION, "model_sha256": model_fingerprint(), "params": to_flat_dict(params),
        "spec": dspec.to_dict(), "missions": [cycle_hash(c) for c in cycles],
        "points_sha256": hashlib.sha256(np.ascontiguousarray(points, dtype=np.float64).tobytes()).hexdigest(),
        "n_routes": int(n_routes), "seed": int(seed), "config": cfg, "box": BOX})


def build_emulator(spec, params, *, n_design: int = 64, n_test: int = 16, n_routes: int = 6, degree: int = 3,
                   seed: int = 0, config=None, missions: RouteMissions | None = None,
                   cache: DesignCache | None = None) -> Emulator:
    """Run the design and the held-out points through the engine (or read them from ``cache``) and fit the
    surrogate (module docstring); ``missions`` a network route's (default: the spec's)."""
    import pandas as pd

    if n_design < 2 or n_test < 1 or n_routes < 1:
        raise EmulatorError(f"emulator: n_design = {n_design}, n_test = {n_test}, n_routes = {n_routes}: need "
                            ">= 2 design points, >= 1 test point and >= 1 route mission")
    train_x, test_x = design_points(n_design, seed), design_points(n_test, seed + 1)
    points = np.concatenate([train_x, test_x])
    m = missions.count if missions is not None and missions.count is not None else n_routes

    def compute():
        return run_design(points, spec, params, n_routes=n_routes, seed=seed, config=config, missions=missions)

    if cache is None:
        (runs, seconds), hit, key = compute(), False, None
    else:
        key = design_key(points, spec, params, n_routes=n_routes, seed=seed, config=config, missions=missions)
        runs, seconds, hit = cache.runs(key, len(points) * m, compute)
    flagged = int((runs["status"] != "ok").sum())
    if flagged > MAX_FLAGGED_SHARE * len(runs):
        counts = runs.loc[runs["status"] != "ok", "status"].value_counts().to_dict()
        raise EmulatorError(f"emulator: {flagged} of {len(runs)} design runs flagged ({counts}); the model does not "
                            "run on this box and route")
    is_test = runs["point"].to_numpy() >= n_design
    x_tr, y_tr, cv_tr = _mean_response(runs[~is_test], train_x)
    test_runs = runs[is_test].copy()
    test_runs["point"] -= n_design
    x_te, y_te, cv_te = _mean_response(test_runs, test_x)
    powers, coef = fit_polynomial(x_tr, y_tr, degree)
    eta = float(np.asarray(params.vehicle.gear_efficiency))
    emu = Emulator(powers=powers, coef=coef, gear_efficiency_file=eta, design=None, test={}, info={})
    pred_tr, pred_te = np.asarray(emu.predict(x_tr)), np.asarray(emu.predict(x_te))
    rel_tr, rel_te = pred_tr / y_tr - 1.0, pred_te / y_te - 1.0
    design = pd.DataFrame(np.concatenate([x_tr, x_te]), columns=list(BOX))
    design["traction_kwh_per_km"] = np.concatenate([y_tr, y_te])
    design["emulated_kwh_per_km"] = np.concatenate([pred_tr, pred_te])
    design["route_cv"] = np.concatenate([cv_tr, cv_te])
    design["set"] = ["train"] * len(y_tr) + ["test"] * len(y_te)
    test = {"points": int(len(y_te)), "max_abs_rel_error": float(np.max(np.abs(rel_te))),
            "rms_rel_error": float(np.sqrt(np.mean(rel_te ** 2))),
            "train_rms_rel_error": float(np.sqrt(np.mean(rel_tr ** 2)))}
    info = {"design_points": int(len(y_tr)), "route_missions": int(m), "seed": int(seed),
            "engine_runs": int(len(runs)), "flagged_runs": flagged, "engine_seconds": float(seconds),
            "route_cv_median": float(np.nanmedian(design["route_cv"])) if m > 1 else None,
            "spec": spec.name, "missions": "spec" if missions is None else missions.source,
            **({} if missions is None or not missions.info else {"network_missions": missions.info}),
            "cache": None if cache is None else {"hit": bool(hit), "key": key, "folder": str(cache.dir)}}
    return dataclasses.replace(emu, design=design, test=test, info=info)


@dataclasses.dataclass(frozen=True)
class RouteEmulators:
    """One emulator a route: ``by_route`` for the routes with their own missions (a network's), ``default``
    (the spec's missions) for every other; the same interface as ``Emulator`` for the likelihood."""

    default: Emulator
    by_route: dict[str, Emulator]

    @property
    def theta_powers(self) -> np.ndarray:
        return self.default.theta_powers

    def emulator_of(self, route) -> Emulator:
        return self.by_route.get(str(route), self.default)

    def at_covariates(self, passengers, ambient_c, routes=None) -> tuple[np.ndarray, np.ndarray]:
        """As ``Emulator.at_covariates``, each mission with its route's emulator (``routes`` (n,) text)."""
        tp, b = self.default.at_covariates(passengers, ambient_c)
        if routes is None or not self.by_route:
            return tp, b
        routes = np.asarray(routes).astype(str)
        pax, temp = np.atleast_1d(np.asarray(passengers, float)), np.atleast_1d(np.asarray(ambient_c, float))
        for route, emu in self.by_route.items():
            sel = routes == route
            if sel.any():
                tpr, br = emu.at_covariates(pax[sel], temp[sel])
                if not np.array_equal(tpr, tp):
                    raise EmulatorError("route emulators of different degrees cannot share a likelihood")
                b[:, sel] = br
        return tp, b

    def sources(self, routes) -> dict[str, dict[str, Any]]:
        """Per route of ``routes``: its missions' source (network or spec) and how many records use them."""
        names, counts = np.unique(np.asarray(routes).astype(str), return_counts=True)
        return {str(r): {"records": int(c), "missions": "network" if str(r) in self.by_route else "spec"}
                for r, c in sorted(zip(names, counts), key=lambda t: -t[1])}

    @property
    def test(self) -> dict[str, float]:
        return self.default.test

    @property
    def info(self) -> dict[str, Any]:
        return self.default.info

    def to_dict(self) -> dict[str, Any]:
        return {**self.default.to_dict(), "network_routes": {r: e.to_dict() for r, e in self.by_route.items()}}


__all__ = ["BOX", "DESIGN_CACHE_VERSION", "TARGETS", "DesignCache", "Emulator", "EmulatorError", "RouteEmulators",
           "RouteMissions", "build_emulator", "design_key", "design_points", "design_spec", "exponents",
           "fit_polynomial", "gear_efficiency", "network_route_missions", "run_design", "theta_scaled"]
