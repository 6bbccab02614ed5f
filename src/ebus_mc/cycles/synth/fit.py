"""Fit the synthesizer's driving-style factors to a route's measured statistics (never to energy).

``fit_style(targets, base, seed)`` searches the style factors of
``STYLE_BOUNDS`` (accelerations, braking, cruising, dwells, traffic) for the
ones whose synthesized cycle (``synthesize(factors, seed)``) has the
statistics ``targets`` (keys of ``cycles.stats.cycle_stats``). The misfit is
the weighted sum of squared relative errors,
``sum_k w_k ((s_k - t_k) / t_k)^2``, minimised by Nelder-Mead (SciPy, bounded,
deterministic: the same call gives the same factors) in the unit cube of the
bounds. Only the cycle's own statistics enter: the energy model is never
run, so a fitted cycle cannot have been chosen for the energy it gives.

``REFERENCE_TARGETS`` are the reference route's: the paper's Table 2 and the
"validation trace" column of ../shared/reference/validation-route-facts.md.
The ``reference`` preset (the ``MissionFactors`` defaults) holds the result
of ``fit_style()`` (a Nelder-Mead polish from ``FIT_START``, itself the best
point of a global search, ``fit_style(global_search=True)``), rounded to 4
significant digits; ``ebus-mc cycles fit`` reruns it and prints it.
"""

from __future__ import annotations

# Lazy imports: start-up time: scipy.optimize loads only when a driving style is fitted

import dataclasses
import math
from typing import Mapping

import numpy as np

from .factors import MissionFactorError, MissionFactors
from ..stats import cycle_stats
from .planner import synthesize
from .presets import PRESETS

#: The reference route's statistics: (target, weight, source). The duration is not fitted: the
#: reference sets ``target_mean_speed_kmh`` (Table 2's 10.43 km in 1548.3 s), which scales the dwells.
REFERENCE_TARGETS: dict[str, tuple[float, float, str]] = {
    "max_speed_kmh": (59.0, 10.0, "Table 2"),
    "max_accel_mps2": (1.67, 10.0, "Table 2"),
    "max_decel_mps2": (2.57, 10.0, "Table 2"),
    "share_accel": (0.33, 1.0, "facts: validation trace"),
    "share_decel": (0.32, 1.0, "facts: validation trace"),
    "share_cruise": (0.23, 1.0, "facts: validation trace"),
    "share_standstill": (0.13, 4.0, "facts: validation trace (13 % standstill)"),
    "mean_accel_mps2": (0.48, 1.0, "facts: validation trace"),
    "mean_decel_mps2": (0.49, 1.0, "facts: validation trace"),
    "p95_accel_mps2": (1.19, 1.0, "facts: validation trace"),
    "p95_decel_mps2": (1.18, 1.0, "facts: validation trace"),
    "rpa_mps2": (0.145, 1.0, "facts: validation trace"),
    "pke_mps2": (0.29, 1.0, "facts: validation trace"),
    "aero_speed2_m2ps2": (101.0, 3.0, "facts: validation trace"),
    "ki_per_km": (1.45, 10.0, "facts: validation trace (PKE / 2 over the aerodynamic speed squared)"),
    "standstill_median_s": (5.0, 1.0, "facts: validation trace"),
    "standstill_mean_s": (10.0, 1.0, "facts: validation trace"),
}

#: Table 2: 10.43 km in 1548.3 s (validation-route-facts.md).
REFERENCE_MEAN_SPEED_KMH = 24.25
#: The dwell mean the fit starts from (facts: standstills of 10 s on average); the mean speed rescales it.
REFERENCE_DWELL_MEAN_S = 10.0

#: The style factors the fit may move, with their search bounds. Route facts the paper gives
#: (length, stops, speed limits, slowdowns per km, elevation, aux) are not among them.
STYLE_BOUNDS: dict[str, tuple[float, float]] = {
    "accel_spread": (0.0, 0.95),
    "accel_spread_power": (0.1, 5.0),
    "decel_spread": (0.0, 0.95),
    "decel_spread_power": (0.1, 5.0),
    "power_to_mass_w_per_kg": (3.0, 14.0),
    "jerk_mps3": (0.5, 3.0),
    "approach_speed_kmh": (0.0, 25.0),
    "approach_decel_mps2": (0.1, 1.0),
    "cruise_fraction": (0.8, 1.1),
    "cruise_spread": (0.0, 0.6),
    "cruise_wobble": (0.0, 0.6),
    "cruise_wobble_length_m": (20.0, 600.0),
    "dwell_cv": (0.1, 2.5),
    "dwell_min_s": (0.0, 5.0),
    "traffic_level": (0.0, 0.8),
    "slowdown_kmh": (10.0, 35.0),
    "zone_length_km": (0.5, 3.0),
    "stop_spacing_cv": (0.2, 1.2),
}

#: Where the recorded fit starts its Nelder-Mead polish: the best point of the earlier searches
#: (``fit_style(global_search=True)`` with all weights of the driving statistics 1, then a polish
#: with the aerodynamic speed and KI at weight 3), rounded to 4 digits.
FIT_START: dict[str, float] = {
    "accel_spread": 0.3563, "accel_spread_power": 4.741, "decel_spread": 0.9335, "decel_spread_power": 0.5473,
    "power_to_mass_w_per_kg": 4.254, "jerk_mps3": 1.255, "approach_speed_kmh": 21.58, "approach_decel_mps2": 0.753,
    "cruise_fraction": 1.07, "cruise_spread": 0.05931, "cruise_wobble": 0.1638, "cruise_wobble_length_m": 439.8,
    "dwell_cv": 2.47, "dwell_min_s": 3.619, "traffic_level": 0.02118, "slowdown_kmh": 20.01,
    "zone_length_km": 2.554, "stop_spacing_cv": 0.4264,
}

#: The search: a seeded differential evolution over the unit cube of the bounds, then Nelder-Mead.
DE_OPTIONS = dict(popsize=8, maxiter=40, seed=1, init="sobol", polish=False, tol=1e-6)
NM_OPTIONS = dict(maxiter=1500, maxfev=1500, xatol=1e-4, fatol=1e-7, adaptive=True)


@dataclasses.dataclass(frozen=True)
class FitResult:
    factors: MissionFactors
    misfit: float
    stats: dict[str, float]
    evaluations: int


def misfit(stats: Mapping[str, float], targets: Mapping[str, tuple[float, float, str]] = REFERENCE_TARGETS) -> float:
    """Weighted sum of squared relative errors of ``stats`` against ``targets``."""
    total = 0.0
    for key, (target, weight, _src) in targets.items():
        value = stats[key]
        if value is None or not math.isfinite(value):
            return math.inf
        total += weight * ((value - target) / target) ** 2
    return total


def style_stats(factors: MissionFactors, seed: int, params=None) -> dict[str, float]:
    """``cycle_stats`` of the synthesized cycle (inf-free: a refused factor set raises)."""
    return cycle_stats(synthesize(factors, seed, params=params))


class _Problem:
    """The misfit as a function of the unit-cube coordinates of ``fields``."""

    def __init__(self, targets, base, seed, fields, params):
        self.targets, self.base, self.seed, self.params = targets, base, seed, params
        self.names = list(fields)
        self.lo = np.array([fields[n][0] for n in self.names])
        self.hi = np.array([fields[n][1] for n in self.names])
        self.count = 0

    def factors(self, x: np.ndarray) -> MissionFactors:
        values = self.lo + (self.hi - self.lo) * np.clip(x, 0.0, 1.0)
        return dataclasses.replace(self.base, **{n: float(v) for n, v in zip(self.names, values)})

    def x_of(self, factors: MissionFactors) -> np.ndarray:
        v = np.array([float(getattr(factors, n)) for n in self.names])
        return np.clip((v - self.lo) / (self.hi - self.lo), 0.0, 1.0)

    def __call__(self, x: np.ndarray) -> float:
        self.count += 1
        try:
            return misfit(style_stats(self.factors(x), self.seed, self.params), self.targets)
        except MissionFactorError:
            return 1e6


def fit_style(targets: Mapping[str, tuple[float, float, str]] = REFERENCE_TARGETS, base: MissionFactors | None = None,
              seed: int = 11, fields: Mapping[str, tuple[float, float]] = STYLE_BOUNDS, params=None,
              global_search: bool = False, nm_options: Mapping | None = None, solve_dwell: bool = True) -> FitResult:
    """The style factors (``fields``) minimising ``misfit`` for ``seed``.

    ``global_search``: differential evolution (``DE_OPTIONS``) first, then
    Nelder-Mead from its best point; False: Nelder-Mead from ``base`` only
    (a local polish). ``base`` supplies the start and every other factor
    (default: the reference preset's factors with ``FIT_START``, and
    ``target_mean_speed_kmh`` set to Table 2's 24.25 km/h so that the
    duration holds while the style moves). Finally ``dwell_for_duration``
    turns the mean speed into a dwell mean. ``fit_style(global_search=False)``
    gives the recorded reference factors (``presets``).
    """
    from scipy.optimize import differential_evolution, minimize

    if base is None:
        base = dataclasses.replace(PRESETS["reference"][0], target_mean_speed_kmh=REFERENCE_MEAN_SPEED_KMH,
                                   dwell_mean_s=REFERENCE_DWELL_MEAN_S, **FIT_START)
    problem = _Problem(targets, base, seed, fields, params)
    cube = [(0.0, 1.0)] * len(problem.names)
    x0 = problem.x_of(base)
    if global_search:
        x0 = differential_evolution(problem, cube, **DE_OPTIONS).x
    res = minimize(problem, x0, method="Nelder-Mead", bounds=cube, options={**NM_OPTIONS, **(nm_options or {})})
    x = res.x if res.fun <= problem(x0) else x0
    best = problem.factors(x)
    if best.target_mean_speed_kmh is not None and solve_dwell:
        best = dwell_for_duration(best, seed, params)
    stats = style_stats(best, seed, params)
    return FitResult(best, misfit(stats, targets), stats, problem.count)


def dwell_for_duration(factors: MissionFactors, seed: int, params=None) -> MissionFactors:
    """``factors`` with ``target_mean_speed_kmh`` replaced by the ``dwell_mean_s`` that gives that mean speed.

    The fit holds the duration with ``target_mean_speed_kmh`` (which scales
    the dwells); a mission factor set keeps the dwells its own, so the fitted
    set gets the dwell mean (bisection, to 0.001 s) that gives the same
    duration with the same seed.
    """
    length_m = int(round(factors.route_length_km * 1000.0))
    want = length_m / (factors.target_mean_speed_kmh / 3.6)
    free = dataclasses.replace(factors, target_mean_speed_kmh=None)

    def excess(mean_s: float) -> float:
        c = synthesize(dataclasses.replace(free, dwell_mean_s=mean_s), seed, params=params)
        return c.duration_s - want

    lo, hi = 0.5, 60.0
    for _ in range(40):
        mid = round(0.5 * (lo + hi), 3)
        if excess(mid) > 0:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 0.002:
            break
    best = min((lo, hi), key=lambda m: abs(excess(m)))
    return dataclasses.replace(free, dwell_mean_s=best)


__all__ = ["REFERENCE_TARGETS", "STYLE_BOUNDS", "FIT_START", "DE_OPTIONS", "NM_OPTIONS", "FitResult", "fit_style", "misfit", "style_stats"]
