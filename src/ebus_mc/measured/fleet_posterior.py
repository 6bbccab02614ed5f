"""A posterior for a bus from its fleet's mission log: NUTS (numpyro) on the model's energy per km.

The statistical model, for mission i of the log (``fleet_records``), with theta the free parameters::

    log(y_i) ~ Normal(log(mu_i(theta)), sigma)
    mu_i = traction(f_r, s, passengers_i, T_i) + aux(P_aux, Q_heat, Q_cool, T_i) * hours_per_km_i

y_i the measured energy per km, T_i the mission-mean ambient temperature, ``traction`` the emulated model
(``fleet_emulator``: the engine run on a design over the route's missions, the spec's or a network route's,
with a measured error), ``aux`` the model's own auxiliary law (``physics.auxiliary``) in kW averaged over the
mission's temperatures (``mission_temperatures``: the maximum-entropy density on the record's [min, max] with
its mean; the mean alone where the record has no range), times the mission's measured hours per km, and sigma
the mission-to-mission residual spread (log scale: a multiplicative spread). What the covariates do not explain
(traffic, a driver, a depot run, the share off the wire) is in sigma.

Route effects (``route_effects``, on by default): a record whose route runs on stand-in missions (the spec's
missions, which stand for every route a network does not give) gets its route's effect b_r on the log scale,
``log(y_i) ~ Normal(log(mu_i) + b_route(i), sigma)``, with ``b_r = tau z_r``, ``z_r ~ Normal(0, 1)`` (the
non-centred form of ``b_r ~ Normal(0, tau)``) and the route-to-route spread tau half-normal. A route run on its
own network trips is simulated as it is driven: no effect (it anchors the physical parameters when there is
one). A record without a route (``"-"``), and in prediction a route the fit has not seen, takes a new route's
effect: Normal(0, tau), so its likelihood's spread is ``sqrt(sigma^2 + tau^2)``. The effect is what the stand-in
missions get wrong about a route (its stops, grades, speeds), one number a route, shrunk towards 0.

Level drift (``drift``, off by default): the bus's level may move slowly over the log's time (tyres, their
seasonal change, maintenance, software, operation): a random walk over calendar quarters on the log scale,
``log(y_i) ~ Normal(log(mu_i) + b_route(i) + l_q(i), sigma)``, with ``l = omega (W - mean(W))``,
``W = (0, z_1, z_1 + z_2, ...)``, ``z ~ Normal(0, 1)`` (non-centred), one step a quarter from the first fitted
quarter to the last, centred over them (so the bus's parameters keep their meaning: its mean over the fit),
and the step size omega half-normal. A mission after the last fitted quarter is predicted from the last
level, the walk going on (its spread grows as sqrt(quarters ahead)); one before the first, from the first.

Free parameters (``FREE``; ``--free`` names a subset, the others stay at the vehicle file's values):

| name | vehicle field | prior (and why: ``Prior.why``) |
|---|---|---|
| ``rolling_resistance`` | ``vehicle.rolling_resistance`` | lognormal around the file's value |
| ``drivetrain_loss_scale`` | ``vehicle.gear_efficiency`` = 1 - s (1 - file value) | lognormal around 1 |
| ``aux_base_w`` | ``auxiliary.constant_power_w`` (and ``base_power_w``) | lognormal around the file's value |
| ``heating_w_per_k`` | ``auxiliary.heating_w_per_k`` | lognormal around the file's value |
| ``cooling_w_per_k`` | ``auxiliary.cooling_w_per_k`` | lognormal around the file's value |
| ``residual_sigma`` (always) | - | half-normal |

Each prior is cut to the emulator's box where the parameter is an emulator input. The heating demand per
kelvin is thermal; its electric power is ``heating_electric_share`` x it / ``heating_cop``, so with electric
heating only that ratio is identified from energies: the COP stays at the file's value and the demand per
kelvin carries the fit (the same for cooling). A bus heated by fuel (share 0) has no electric heating to fit.

Sampling: numpyro's NUTS, ``chains`` chains (vectorized), ``warmup`` + ``samples`` each. Diagnostics
(``numpyro.diagnostics``): split R-hat, effective sample size, divergent transitions.
"""

from __future__ import annotations

# Lazy imports: start-up time: JAX, numpyro and pandas load only when a posterior is sampled or used

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .fleet import BAND_EDGES_C, TEMPERATURE_BANDS, band_index
from .fleet_emulator import BOX, Emulator, gear_efficiency


class PosteriorError(ValueError):
    """A fleet calibration cannot be set up (an unknown free parameter, too few missions)."""


@dataclasses.dataclass(frozen=True)
class Prior:
    """A lognormal prior (median, sigma_log), cut to [lower, upper] (None: uncut); ``half_normal`` for sigma."""

    median: float
    sigma_log: float
    lower: float | None
    upper: float | None
    unit: str
    why: str
    half_normal_scale: float | None = None


#: Free-parameter name -> vehicle field it sets (``drivetrain_loss_scale`` through the gear efficiency).
FREE = {"rolling_resistance": "vehicle.rolling_resistance", "drivetrain_loss_scale": "vehicle.gear_efficiency",
        "aux_base_w": "auxiliary.constant_power_w", "heating_w_per_k": "auxiliary.heating_w_per_k",
        "cooling_w_per_k": "auxiliary.cooling_w_per_k"}

DEFAULT_FREE = tuple(FREE)

#: The residual spread's name (always sampled).
SIGMA = "residual_sigma"

#: The route-to-route spread's name (sampled with route effects) and the record's route when it has none.
ROUTE_SPREAD = "route_spread"
NO_ROUTE = "-"


#: The level drift's step size (sampled with drift), its draws' columns and the step of its walk.
DRIFT_STEP = "level_drift"


def level_name(quarter: int) -> str:
    """The draws' column of the level in absolute quarter ``quarter`` (year x 4 + quarter - 1): ``level[2020Q3]``."""
    return f"level[{quarter // 4}Q{quarter % 4 + 1}]"


def quarter_index(starts) -> np.ndarray:
    """(n,) absolute calendar quarters (year x 4 + quarter - 1) of the missions' start times."""
    import pandas as pd

    t = pd.DatetimeIndex(pd.to_datetime(pd.Series(starts), utc=True))
    return (t.year.to_numpy() * 4 + t.quarter.to_numpy() - 1).astype(np.int64)


@dataclasses.dataclass(frozen=True)
class DriftPeriods:
    """The quarters of a level drift: ``first`` (absolute, ``quarter_index``) and ``count`` (first to last fitted)."""

    first: int
    count: int

    @property
    def last(self) -> int:
        return self.first + self.count - 1

    def onehot(self, starts) -> np.ndarray:
        """(n, count) float32: each mission's fitted quarter (one outside them: the nearest end)."""
        q = np.clip(quarter_index(starts) - self.first, 0, self.count - 1)
        return np.eye(self.count, dtype=np.float32)[q]


def drift_periods(starts) -> DriftPeriods | None:
    """The drift's quarters of a fit on missions starting at ``starts``; None within one quarter (no walk)."""
    q = quarter_index(starts)
    if q.size == 0 or q.max() == q.min():
        return None
    return DriftPeriods(first=int(q.min()), count=int(q.max() - q.min() + 1))


def route_effect_name(route: str) -> str:
    """The draws' column of a route's effect (log scale)."""
    return f"route_effect[{route}]"


@dataclasses.dataclass(frozen=True)
class RouteLevels:
    """Which routes carry an effect: ``effects`` (routes of the fitted records on stand-in missions, one effect
    each, in this order) and ``anchored`` (routes on their own network trips: no effect)."""

    effects: tuple[str, ...]
    anchored: tuple[str, ...] = ()

    def index(self, routes) -> np.ndarray:
        """(n,) int per record: i < len(effects) its route's effect, len(effects) anchored (effect 0),
        len(effects) + 1 a new route's effect (no route, or a route the fit has not seen)."""
        routes = np.asarray(routes).astype(str)
        pos = {r: i for i, r in enumerate(self.effects)}
        pos.update({r: len(self.effects) for r in self.anchored})
        return np.array([pos.get(r, len(self.effects) + 1) if r != NO_ROUTE else len(self.effects) + 1
                         for r in routes], dtype=np.int32)


def route_levels(routes, emulator) -> RouteLevels | None:
    """The route levels of a fit on records of ``routes``: a route the emulator runs on its own (network) trips
    is anchored, every other named route gets an effect (sorted by name). None where the records name fewer than
    two routes: one route's effect could not be told from the bus's own parameters."""
    named = {str(r) for r in np.asarray(routes).astype(str)} - {NO_ROUTE}
    if len(named) < 2:
        return None
    own = tuple(sorted(getattr(emulator, "by_route", {}) or {}))
    return RouteLevels(effects=tuple(sorted(named - set(own))), anchored=own)


def priors(params) -> dict[str, Prior]:
    """The prior of every free parameter, from the vehicle file's values (each with its reason)."""
    v, aux = params.vehicle, params.auxiliary
    fr = float(np.asarray(v.rolling_resistance))
    eta = float(np.asarray(v.gear_efficiency))
    pa = float(np.asarray(aux.constant_power_w))
    qh = float(np.asarray(aux.heating_w_per_k))
    qc = float(np.asarray(aux.cooling_w_per_k))
    box = {k: (lo, hi) for k, (lo, hi, _, _) in BOX.items()}
    return {
        "rolling_resistance": Prior(fr, 0.35, *box["rolling_resistance"], "-",
                                    f"lognormal, median = the vehicle file's {fr:g}; sigma_log 0.35 (90 % within "
                                    "x/1.78): C3 city-bus tyres measure 0.005-0.007 on the drum (ISO 28580) and "
                                    "real streets, winter and wear add to it, so the file's value is uncertain "
                                    "by tens of per cent; cut to the emulator's box"),
        "drivetrain_loss_scale": Prior(1.0, 0.5, *box["drivetrain_loss_scale"], "-",
                                       f"lognormal, median 1 (the file's gear efficiency {eta:g}); sigma_log 0.5: "
                                       "the loss of an unpublished portal axle is known to a factor of about 2 "
                                       "(gear efficiencies 0.92-0.98); cut to the emulator's box"),
        "aux_base_w": Prior(pa, 0.5, 100.0, None, "W",
                            f"lognormal, median = the file's {pa:g} W (scaled from a 12 m bus, not measured); "
                            "sigma_log 0.5: base loads of city buses span 2-10 kW"),
        "heating_w_per_k": Prior(qh, 0.5, 1.0, None, "W/K",
                                 f"lognormal, median = the file's {qh:g} W/K (an assumption scaled from a 12 m "
                                 "bus); sigma_log 0.5: a factor of ~2 either way (insulation, door openings, "
                                 "set point)"),
        "cooling_w_per_k": Prior(qc, 0.5, 1.0, None, "W/K",
                                 f"lognormal, median = the file's {qc:g} W/K (an assumption); sigma_log 0.5: a "
                                 "factor of ~2 either way"),
        SIGMA: Prior(0.0, 0.0, 0.0, None, "-", "half-normal, scale 0.25 on the log of energy per km: day-to-day "
                     "spreads of a bus's energy per km are 5-25 % (weakly informative)", half_normal_scale=0.25),
        ROUTE_SPREAD: Prior(0.0, 0.0, 0.0, None, "-",
                            "half-normal, scale 0.15 on the log of energy per km: the routes of one city differ in "
                            "stop spacing, grades and speeds, and one stand-in route misses them by a few to some "
                            "tens of per cent (weakly informative: 90 % of its mass below 0.25)",
                            half_normal_scale=0.15),
        DRIFT_STEP: Prior(0.0, 0.0, 0.0, None, "-",
                          "half-normal, scale 0.03 on the log of energy per km a quarter: a bus's consumption at "
                          "the same covariates drifts by a few per cent a year at most (tyre wear and seasonal "
                          "tyres, maintenance, software, operation); weakly informative, 90 % of its mass below "
                          "0.05 a quarter", half_normal_scale=0.03),
    }


def check_free(names: Sequence[str] | None, params) -> tuple[str, ...]:
    """The free parameters (short names or vehicle field paths), checked; default ``DEFAULT_FREE``."""
    by_path = {v: k for k, v in FREE.items()}
    out = []
    for raw in (names or DEFAULT_FREE):
        name = by_path.get(raw.strip(), raw.strip())
        if name == SIGMA:
            continue
        if name not in FREE:
            raise PosteriorError(f"--free: unknown parameter {raw!r}; a fleet calibration fits "
                                 f"{', '.join(FREE)} (or their fields {', '.join(FREE.values())})")
        if name in out:
            raise PosteriorError(f"--free: {raw!r} is named twice")
        out.append(name)
    if "heating_w_per_k" in out and float(np.asarray(params.auxiliary.heating_electric_share)) == 0.0:
        raise PosteriorError("--free heating_w_per_k: the vehicle heats by fuel (auxiliary.heating_electric_share "
                             "= 0), so its energy per km carries no heating to fit")
    if not out:
        raise PosteriorError("--free: no parameter named")
    return tuple(out)


# ---------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------

#: Equal-probability cells of a mission's temperature distribution whose midpoints carry the HVAC law.
TEMPERATURE_NODES = 32


def range_exponent(r) -> np.ndarray:
    """kappa of the density proportional to exp(kappa x) on [0, 1] whose mean is ``r`` (0 < r < 1; kappa 0 at
    r = 1/2): the mean 1 / (1 - exp(-kappa)) - 1 / kappa increases with kappa, solved by bisection."""
    r = np.clip(np.asarray(r, float), 1e-3, 1.0 - 1e-3)
    lo, hi = np.full(r.shape, -1000.0), np.full(r.shape, 1000.0)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        for _ in range(80):
            k = 0.5 * (lo + hi)
            small = np.abs(k) < 1e-6
            mean = np.where(small, 0.5 + k / 12.0, 1.0 / -np.expm1(-k) - 1.0 / np.where(small, 1.0, k))
            lo, hi = np.where(mean < r, k, lo), np.where(mean < r, hi, k)
    return 0.5 * (lo + hi)


def mission_temperatures(mean_c, min_c, max_c, nodes: int = TEMPERATURE_NODES) -> np.ndarray:
    """(nodes, n) ambient temperatures standing for each mission's time at temperature (equal weights).

    The assumption: over a mission the ambient temperature is distributed between the record's minimum and
    maximum with the density of most entropy (the least committal) that has the record's mean, proportional to
    exp(kappa T) on [min, max] (uniform when the mean is midway; weighted towards the end where the mission
    spends its hours, as a night-and-morning mission near its minimum). The nodes are its quantiles at the
    cells' midpoints (k + 1/2) / nodes. A mission without a minimum and maximum (or with min = max) has every
    node at its mean."""
    mean = np.asarray(mean_c, float)
    lo, hi = np.asarray(min_c, float), np.asarray(max_c, float)
    width = hi - lo
    has = np.isfinite(lo) & np.isfinite(hi) & (width > 0)
    w = np.where(has, width, 1.0)
    kappa = range_exponent(np.where(has, (mean - np.where(has, lo, 0.0)) / w, 0.5))
    u = ((np.arange(nodes) + 0.5) / nodes)[:, None]
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        k = np.where(np.abs(kappa) < 1e-6, 1.0, kappa)
        x = np.where(kappa > 0, 1.0 + np.log(u + (1.0 - u) * np.exp(-k)) / k, np.log1p(u * np.expm1(k)) / k)
    x = np.where(np.abs(kappa) < 1e-6, u, np.clip(x, 0.0, 1.0))
    return np.where(has, np.where(has, lo, 0.0) + w * x, mean)


def _covariates(frame, emulator: Emulator, temperature_range: bool = True,
                levels: RouteLevels | None = None, drift: DriftPeriods | None = None) -> dict[str, Any]:
    """The missions' covariates, with the emulator's polynomial evaluated at them (``Emulator.at_covariates``;
    a ``RouteEmulators`` picks each mission's route), the temperature nodes of the HVAC law
    (``mission_temperatures``; with ``temperature_range`` False, or a frame without min/max, the mean) and, with
    route ``levels``, each mission's route index (``RouteLevels.index``)."""
    pax, temp = frame["passengers"].to_numpy(float), frame["ambient_c"].to_numpy(float)
    routes = frame["route"].to_numpy(str) if "route" in frame else None
    _, b = emulator.at_covariates(pax, temp, routes)
    if temperature_range and "ambient_min_c" in frame and "ambient_max_c" in frame:
        nodes = mission_temperatures(temp, frame["ambient_min_c"].to_numpy(float),
                                     frame["ambient_max_c"].to_numpy(float))
    else:
        nodes = temp[None, :]
    out = {"ambient_c": nodes.astype(np.float32), "hours_per_km": frame["hours_per_km"].to_numpy(np.float32),
           "b": b.astype(np.float32)}
    if levels is not None:
        idx = levels.index(routes if routes is not None else np.full(len(frame), NO_ROUTE))
        out["route_onehot"] = np.eye(len(levels.effects) + 2, dtype=np.float32)[idx]   # last column: a new route
    if drift is not None:
        out["quarter_onehot"] = drift.onehot(frame["start"])
    return out


def mean_energy(theta: dict, cov: dict, params, theta_powers):
    """mu_i (kWh/km) for parameter values ``theta`` (name -> scalar or (k,) draws; missing: the file's) at the
    missions' covariates (``_covariates``; ``theta_powers`` from ``Emulator.at_covariates``); draws broadcast
    to (k, n)."""
    import jax.numpy as jnp

    from .fleet_emulator import theta_scaled
    from ..physics.auxiliary import aux_power, hvac_offset

    aux = params.auxiliary
    file = {"rolling_resistance": params.vehicle.rolling_resistance, "drivetrain_loss_scale": 1.0,
            "aux_base_w": aux.constant_power_w, "heating_w_per_k": aux.heating_w_per_k,
            "cooling_w_per_k": aux.cooling_w_per_k}
    th = {k: jnp.asarray(theta.get(k, file[k]), jnp.float32)[..., None] for k in file}
    z0, z1 = theta_scaled(th["rolling_resistance"], th["drivetrain_loss_scale"])  # (k, 1) or (1,)
    phi = jnp.stack([z0 ** int(e0) * z1 ** int(e1) for e0, e1 in theta_powers], axis=-2)  # (..., a, 1)
    traction = jnp.sum(phi * jnp.asarray(cov["b"]), axis=-2)
    temp = jnp.asarray(cov["ambient_c"])
    temp = temp[None, :] if temp.ndim == 1 else temp                 # (q, n): each mission's temperature nodes
    ta = {k: th[k][..., None] for k in ("aux_base_w", "heating_w_per_k", "cooling_w_per_k")}  # (k, 1, 1)
    aux_fit = dataclasses.replace(aux, constant_power_w=ta["aux_base_w"], base_power_w=ta["aux_base_w"],
                                  heating_w_per_k=ta["heating_w_per_k"], cooling_w_per_k=ta["cooling_w_per_k"])
    # the model's own law at every node, averaged over the nodes (equal weights): the mission's mean power
    aux_kw = jnp.mean(aux_power(aux_fit, aux_fit.constant_power_w, hvac_offset(aux_fit, temp)), axis=-2) / 1000.0
    return traction + aux_kw * jnp.asarray(cov["hours_per_km"])


def numpyro_model(cov, log_y, *, free: tuple[str, ...], prior: dict[str, Prior], params, theta_powers,
                  levels: RouteLevels | None = None, drift: DriftPeriods | None = None):
    """The numpyro model (module docstring); ``log_y`` None samples the prior predictive; ``levels`` None: no
    route effects; ``drift`` None: no level drift."""
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    theta = {}
    for name in free:
        p = prior[name]
        # numpyro's two-sided truncation with an infinite end samples inf: give only the finite ends
        ends = {k: math.log(v) for k, v in (("low", p.lower), ("high", p.upper)) if v is not None}
        z = numpyro.sample(f"log_{name}", dist.TruncatedNormal(math.log(p.median), p.sigma_log, **ends))
        theta[name] = numpyro.deterministic(name, jnp.exp(z))
    sigma = numpyro.sample(SIGMA, dist.HalfNormal(prior[SIGMA].half_normal_scale))
    mu = mean_energy(theta, cov, params, theta_powers)
    loc, scale = jnp.log(jnp.maximum(mu, 1e-3)), sigma
    if levels is not None:
        tau = numpyro.sample(ROUTE_SPREAD, dist.HalfNormal(prior[ROUTE_SPREAD].half_normal_scale))
        b = jnp.zeros((0,))
        if levels.effects:
            z = numpyro.sample("route_z", dist.Normal(0.0, 1.0).expand([len(levels.effects)]).to_event(1))
            b = numpyro.deterministic("route_effect", tau * z)
        b_all = jnp.concatenate([b, jnp.zeros((2,))])          # anchored and new routes: 0 in the mean
        loc = loc + cov["route_onehot"] @ b_all                # a product, not a gather: no scatter in the gradient
        new = cov["route_onehot"][:, -1]                       # a new route's effect, integrated out
        scale = jnp.sqrt(sigma ** 2 + tau ** 2 * new)
    if drift is not None:
        omega = numpyro.sample(DRIFT_STEP, dist.HalfNormal(prior[DRIFT_STEP].half_normal_scale))
        steps = numpyro.sample("level_z", dist.Normal(0.0, 1.0).expand([drift.count - 1]).to_event(1))
        walk = jnp.concatenate([jnp.zeros((1,)), jnp.cumsum(steps)])
        level = numpyro.deterministic("level", omega * (walk - jnp.mean(walk)))
        loc = loc + cov["quarter_onehot"] @ level
    numpyro.sample("log_y", dist.Normal(loc, scale), obs=log_y)


@dataclasses.dataclass(frozen=True)
class Posterior:
    free: tuple[str, ...]
    draws: Any                 # DataFrame: chain, draw, each free parameter, residual_sigma
    diagnostics: dict[str, Any]
    priors: dict[str, Prior]
    seconds: dict[str, float]
    temperature_range: bool = True   # the HVAC law over each mission's min-max range (``mission_temperatures``)
    routes: RouteLevels | None = None  # the route effects' levels; None: fitted without route effects
    drift: DriftPeriods | None = None  # the level drift's quarters; None: fitted without drift


def sampler(emulator: Emulator, params, *, free: Sequence[str], chains: int, warmup: int, samples: int,
            target_accept: float = 0.9, levels: RouteLevels | None = None, drift: DriftPeriods | None = None):
    """numpyro's NUTS on ``numpyro_model`` (the prior, the free set and the emulator's structure bound), for
    ``run(key, covariates, log_y)``; the data are traced arguments, so one sampler compiles once for every data
    set of the same size."""
    import functools

    from numpyro.infer import MCMC, NUTS

    tp = emulator.theta_powers
    model = functools.partial(numpyro_model, free=tuple(free), prior=priors(params), params=params, theta_powers=tp,
                              levels=levels, drift=drift)
    return MCMC(NUTS(model, target_accept_prob=target_accept), num_warmup=warmup, num_samples=samples,
                num_chains=chains, chain_method="vectorized", progress_bar=False, jit_model_args=True)


def fit(records, emulator: Emulator, params, *, free: Sequence[str] | None = None, chains: int = 4,
        warmup: int = 1000, samples: int = 1000, seed: int = 0, target_accept: float = 0.9,
        temperature_range: bool = True, route_effects: bool = True, drift: bool = False) -> Posterior:
    """NUTS on the missions of ``records`` (a RecordsLog or its frame); ``temperature_range`` False drives the
    HVAC law at the mission-mean temperature only; ``route_effects`` False fits no route effects; ``drift``
    True fits a level drift over the quarters (module docstring)."""
    import jax
    import pandas as pd
    from numpyro.diagnostics import effective_sample_size, split_gelman_rubin

    frame = getattr(records, "frame", records)
    if len(frame) < 10:
        raise PosteriorError(f"records: {len(frame)} missions; a fleet calibration needs at least 10")
    free = check_free(free, params)
    prior = priors(params)
    levels = route_levels(frame["route"] if "route" in frame else [], emulator) if route_effects else None
    periods = drift_periods(frame["start"]) if drift else None
    cov = _covariates(frame, emulator, temperature_range, levels, periods)
    log_y = np.log(frame["kwh_per_km"].to_numpy(np.float32))
    mcmc = sampler(emulator, params, free=free, chains=chains, warmup=warmup, samples=samples,
                   target_accept=target_accept, levels=levels, drift=periods)
    t0 = time.perf_counter()
    mcmc.run(jax.random.PRNGKey(seed), cov, log_y, extra_fields=("diverging", "num_steps"))
    grouped = mcmc.get_samples(group_by_chain=True)
    jax.block_until_ready(grouped)
    seconds = time.perf_counter() - t0
    names = list(free) + [SIGMA]
    if levels is not None:
        names.append(ROUTE_SPREAD)
        for j, route in enumerate(levels.effects):
            grouped[route_effect_name(route)] = grouped["route_effect"][..., j]
            names.append(route_effect_name(route))
    if periods is not None:
        names.append(DRIFT_STEP)
        for j in range(periods.count):
            grouped[level_name(periods.first + j)] = grouped["level"][..., j]
            names.append(level_name(periods.first + j))
    extra = mcmc.get_extra_fields(group_by_chain=True)
    diag = {"sampler": "numpyro NUTS", "numpyro_version": _version("numpyro"), "chains": chains,
            "temperature": (f"HVAC law over each mission's min-max range ({TEMPERATURE_NODES} nodes of the "
                            "maximum-entropy density with the record's mean)" if temperature_range else
                            "HVAC law at the mission-mean temperature"),
            "route_effects": None if levels is None else {"effects": list(levels.effects),
                                                          "anchored": list(levels.anchored)},
            "drift": None if periods is None else {
                "step": "calendar quarter",
                "quarters": [level_name(periods.first + j)[6:-1] for j in range(periods.count)]},
            "warmup": warmup, "samples_per_chain": samples, "target_accept": target_accept,
            "divergences": int(np.asarray(extra["diverging"]).sum()),
            "mean_leapfrog_steps": float(np.asarray(extra["num_steps"]).mean()), "parameters": {}}
    cols: dict[str, np.ndarray] = {}
    for name in names:
        x = np.asarray(grouped[name], float)
        diag["parameters"][name] = {
            "r_hat": float(split_gelman_rubin(x)) if chains > 1 else None,
            "ess": float(effective_sample_size(x)) if chains > 1 else None,
            "median": float(np.median(x)), "p5": float(np.quantile(x, 0.05)), "p95": float(np.quantile(x, 0.95)),
            "mean": float(x.mean()), "sd": float(x.std(ddof=1))}
        cols[name] = x.reshape(-1)
    judged = [p for p in diag["parameters"].values() if p["r_hat"] is not None]
    diag["max_r_hat"] = max((p["r_hat"] for p in judged), default=None)
    diag["min_ess"] = min((p["ess"] for p in judged), default=None)
    diag["checks"] = {"r_hat_le_1.01": None if diag["max_r_hat"] is None else bool(diag["max_r_hat"] <= 1.01),
                      "ess_ge_400": None if diag["min_ess"] is None else bool(diag["min_ess"] >= 400),
                      "no_divergences": diag["divergences"] == 0}
    draws = pd.DataFrame({"chain": np.repeat(np.arange(chains), samples), "draw": np.tile(np.arange(samples), chains),
                          **cols})
    diag["at_box_edge"] = _edge_share(draws, free)
    return Posterior(free=free, draws=draws, diagnostics=diag, priors=prior, seconds={"nuts_s": seconds},
                     temperature_range=temperature_range, routes=levels, drift=periods)


def _edge_share(draws, free) -> dict[str, float]:
    """Per emulated parameter: the share of draws within 1 % of the emulator box's ends (it should be ~0)."""
    out = {}
    for name in free:
        if name in BOX:
            lo, hi, log, _ = BOX[name]
            x = draws[name].to_numpy()
            span = (math.log(hi) - math.log(lo)) if log else (hi - lo)
            pos = (np.log(x) - math.log(lo)) / span if log else (x - lo) / span
            out[name] = float(np.mean((pos < 0.01) | (pos > 0.99)))
    return out


def _version(pkg: str) -> str:
    from importlib.metadata import version

    return version(pkg)


# ---------------------------------------------------------------------------
# Prediction
# ---------------------------------------------------------------------------

def predictive(post: Posterior, frame, emulator: Emulator, params, *, max_draws: int = 1000,
               seed: int = 1) -> dict[str, np.ndarray]:
    """Posterior predictive energy per km of each mission of ``frame``: draws (k, n) with the residual, and per
    mission its median, p5, p95 and PIT (share of predictive draws below the measured value)."""
    rng = np.random.default_rng(seed)
    d = post.draws
    idx = np.linspace(0, len(d) - 1, min(max_draws, len(d))).astype(int)
    theta = {k: d[k].to_numpy()[idx] for k in post.free}
    sigma = d[SIGMA].to_numpy()[idx]
    cov = _covariates(frame, emulator, post.temperature_range)
    mu = np.asarray(mean_energy(theta, cov, params, emulator.theta_powers))
    mu = mu * np.exp(route_draws(post, frame, idx, rng) + level_draws(post, frame, idx, rng))
    y = mu * np.exp(sigma[:, None] * rng.standard_normal(mu.shape))
    obs = frame["kwh_per_km"].to_numpy(float)
    return {"draws": y, "mean_draws": mu, "median": np.median(y, axis=0), "p5": np.quantile(y, 0.05, axis=0),
            "p95": np.quantile(y, 0.95, axis=0), "pit": np.mean(y < obs[None, :], axis=0), "observed": obs}


def route_draws(post: Posterior, frame, idx: np.ndarray, rng) -> np.ndarray:
    """(k, n) route effects of the missions of ``frame`` at the draws ``idx``: a fitted route's own draws, 0 for an
    anchored route, and for a route the fit has not seen one new draw Normal(0, tau) a posterior draw, shared by
    its missions (a record without a route: one its own); zeros without route effects."""
    n = len(frame)
    b = np.zeros((len(idx), n))
    levels = post.routes
    if levels is None:
        return b
    routes = frame["route"].to_numpy(str) if "route" in frame else np.full(n, NO_ROUTE)
    pos = levels.index(routes)
    for j, route in enumerate(levels.effects):
        b[:, pos == j] = post.draws[route_effect_name(route)].to_numpy()[idx][:, None]
    tau = post.draws[ROUTE_SPREAD].to_numpy()[idx]
    new = pos == len(levels.effects) + 1
    for route in sorted(set(routes[new])):
        sel = new & (routes == route)
        z = (rng.standard_normal((len(idx), int(sel.sum()))) if route == NO_ROUTE
             else rng.standard_normal((len(idx), 1)))
        b[:, sel] = tau[:, None] * z
    return b


def level_draws(post: Posterior, frame, idx: np.ndarray, rng) -> np.ndarray:
    """(k, n) drift levels of the missions of ``frame`` at the draws ``idx``: a fitted quarter's level; a quarter
    after the last fitted one the last level with the walk going on (one path a draw, shared by the missions of
    a quarter), before the first one the first level walked back; zeros without drift."""
    n = len(frame)
    out = np.zeros((len(idx), n))
    per = post.drift
    if per is None:
        return out
    q = quarter_index(frame["start"])
    level = {per.first + j: post.draws[level_name(per.first + j)].to_numpy()[idx] for j in range(per.count)}
    omega = post.draws[DRIFT_STEP].to_numpy()[idx]
    ahead, back = int(max(q.max(initial=per.last) - per.last, 0)), int(max(per.first - q.min(initial=per.first), 0))
    if ahead:      # one random-walk path a draw, from the last fitted level on
        path = level[per.last][:, None] + omega[:, None] * np.cumsum(rng.standard_normal((len(idx), ahead)), axis=1)
        level.update({per.last + h + 1: path[:, h] for h in range(ahead)})
    if back:
        path = level[per.first][:, None] + omega[:, None] * np.cumsum(rng.standard_normal((len(idx), back)), axis=1)
        level.update({per.first - h - 1: path[:, h] for h in range(back)})
    for quarter in np.unique(q):
        out[:, q == quarter] = level[int(quarter)][:, None]
    return out


#: Targets of a prediction check: fleet median within 3 %, every band median within 5 %, 90 % interval covering
#: 85-95 % of the missions.
PREDICTION_TARGETS = {"median": 0.03, "band_median": 0.05, "coverage_90": (0.85, 0.95)}


def prediction_check(pred: dict[str, np.ndarray], frame, label: str) -> dict[str, Any]:
    """Predicted against measured: fleet median, medians by temperature band, 90 % coverage, the PIT histogram."""
    obs = pred["observed"]
    y = pred["draws"]
    med_obs, med_pred = float(np.median(obs)), float(np.median(y))
    cover = float(np.mean((obs >= pred["p5"]) & (obs <= pred["p95"])))
    bands = []
    b_obs = band_index(frame["ambient_c"].to_numpy(float))
    for i, name in enumerate(TEMPERATURE_BANDS):
        sel = b_obs == i
        if not sel.any():
            bands.append({"band": name, "missions": 0, "measured_median": None, "predicted_median": None,
                          "rel_diff": None, "ok": None})
            continue
        mo, mp = float(np.median(obs[sel])), float(np.median(y[:, sel]))
        rel = mp / mo - 1.0
        bands.append({"band": name, "missions": int(sel.sum()), "measured_median": mo, "predicted_median": mp,
                      "rel_diff": rel, "coverage_90": float(np.mean((obs[sel] >= pred["p5"][sel])
                                                                     & (obs[sel] <= pred["p95"][sel]))),
                      "ok": bool(abs(rel) <= PREDICTION_TARGETS["band_median"])})
    lo, hi = PREDICTION_TARGETS["coverage_90"]
    judged = [b["ok"] for b in bands if b["ok"] is not None]
    hist, _ = np.histogram(pred["pit"], bins=10, range=(0.0, 1.0))
    return {"set": label, "missions": int(obs.size), "measured_median": med_obs, "predicted_median": med_pred,
            "median_rel_diff": med_pred / med_obs - 1.0, "coverage_90": cover, "bands": bands,
            "pit_histogram": hist.tolist(), "band_edges_c": list(BAND_EDGES_C),
            "checks": {"median_within_3pct": bool(abs(med_pred / med_obs - 1.0) <= PREDICTION_TARGETS["median"]),
                       "band_medians_within_5pct": bool(judged) and all(judged),
                       "coverage_90_in_85_95": bool(lo <= cover <= hi)}}


__all__ = ["DEFAULT_FREE", "DRIFT_STEP", "FREE", "NO_ROUTE", "PREDICTION_TARGETS", "ROUTE_SPREAD", "SIGMA",
           "TEMPERATURE_NODES", "DriftPeriods", "Posterior", "PosteriorError", "Prior", "RouteLevels", "check_free",
           "drift_periods", "fit", "level_draws", "level_name", "mean_energy", "mission_temperatures",
           "numpyro_model", "prediction_check", "predictive", "priors", "quarter_index", "range_exponent",
           "route_draws", "route_effect_name", "route_levels", "sampler"]
