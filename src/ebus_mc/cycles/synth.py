"""Synthetic drive cycles from mission factors, deterministic for a seed.

``synthesize(factors, seed) -> Cycle`` builds a bus mission in five steps, each
drawing from its own random stream (``numpy.random.SeedSequence(seed,
spawn_key=(k,))``), so that changing one group of factors leaves the other
draws as they were (e.g. ``best`` and ``worst`` share one seed and so the same
hills, mirrored):

1. Route and stops (stream ``stops``): ``n = floor(stops_per_km * L) + B`` stops
   with ``B ~ Bernoulli(fraction)`` (unbiased rounding), the last one at the
   terminus (so the realized stops per km match the factor on average). The
   gaps between stops are ``min_stop_spacing_m`` plus a Dirichlet share of the
   rest (coefficient of variation ``stop_spacing_cv``). Dwell times at the
   intermediate stops (stream ``dwell``) are ``dwell_min_s`` plus a gamma
   variable, with mean ``dwell_mean_s`` and coefficient of variation
   ``dwell_cv`` in all.
2. Speed limits by position: ``speed_limit_kmh``, a ``zone_speed_kmh`` zone of
   ``zone_length_km`` (placed over the longest stop-to-stop stretch unless
   ``zone_start_km`` is given), slowdowns for turns and roundabouts
   (``slowdowns_per_km`` at about ``slowdown_kmh``), the driver's cruise
   speed ``cruise_fraction`` of the limit (lowered per stretch by up to
   ``cruise_spread``; the stretch with the zone keeps the full fraction), and
   traffic: the paper's device, the speed capped at ``traffic_speed_kmh`` at
   a share ``traffic_level`` of the accelerations from a stop (every k-th one
   for ``traffic_pattern="periodic"``, e.g. level 0.5 = every other; random
   for ``"random"``), over ``traffic_length_m`` after the stop or the whole
   stretch (None).
3. Driving style, on a 1 m position grid: a forward pass accelerates at
   ``accel_mps2`` (per stretch lowered by up to ``accel_spread``; at least
   one stretch uses the full level) but never beyond what the bus can give:
   ``power_to_mass_w_per_kg / v - g (grade + f_r)`` (so accelerations fall
   with speed like a real bus) and ``force_to_mass_n_per_kg - g (grade +
   f_r)`` (the motor torque limit on a hill); a backward pass brakes at
   ``decel_mps2`` (same spread rule) for stops, slowdowns and lower limits.
   The same power budget caps the cruise speed on steep climbs and descents.
   Position is converted to time exactly (constant acceleration per grid
   cell) and, after the dwells are inserted, sampled at ``dt_s`` (0.1 s by
   default, the 10 Hz of the measured route). Finally a centred moving average
   of width ``max(accel, decel) / jerk_mps3`` makes the acceleration ramp
   (jerk at most ``jerk_mps3``, twice that where full acceleration turns
   straight into full braking) so that a speed controller can follow; it keeps
   the distance and the stop positions, and the dwells are lengthened
   beforehand by exactly the standstill the filter takes away. Plateaus of
   acceleration longer than the window keep their full level, so the
   statistics' maximum acceleration and deceleration are the factor values.
4. Elevation (stream ``elevation``): ``hills_per_km * L`` hills (unbiased
   rounding), each an up side and a down side of one height, the whole hill
   about ``hill_length_m`` long (x U(0.5, 1.5)). The steep sides have the
   grade ``|max_grade|`` at the peak (the steepest exactly, the others lower
   by up to ``hill_grade_spread``), the other sides ``counter_grade_ratio``
   times that; a negative ``max_grade`` makes the steep sides downhill
   (mirrored hills). Each side's grade is a Tukey window (``hill_taper`` = 1:
   a smooth raised cosine; 0: a constant ramp). A hill's height follows from
   its grades and length, so ``max_grade`` is a true grade amplitude (heights
   scale with it; with ``total_climb_m`` given the heights are scaled to that
   climb instead). The net rise ``net_rise_m`` is then added, exactly, to the
   sides that go its way (lengthening them at their grades). The order of
   the sides is drawn so that the elevation stays inside
   ``elevation_band_m`` when one is given and possible (``meta
   ["elevation_band_met"]`` says whether it was). Flat stretches fill the
   rest of the route; hills that would not fit are made lower (not steeper)
   to fill 90 % of it (``meta["hills_scaled"]`` < 1).
5. Auxiliary power (stream ``aux``): a stationary Gauss-Markov process
   (correlation time ``aux_correlation_s``) mapped through the piecewise
   linear quantile function through (0, ``aux_min_kw``), (0.05, ``aux_p5_kw``),
   (0.5, median), (0.95, ``aux_p95_kw``), (1, ``aux_max_kw``), the median
   chosen so that the mean is ``aux_mean_kw``. The ranks of the process are
   used, so the realized mean, p5, p95 and max are the requested ones to
   within a sample. ``aux_mean_kw=None``: no aux trace (the model then uses
   its parameter constant).

``target_mean_speed_kmh`` (None by default) rescales the dwells so that the
mean speed (distance / duration) is exactly that value; the dwell factors
then only shape the distribution.

The defaults of ``MissionFactors`` are the reference route (Espoo line 11,
the paper's Table 2 and ../shared/reference/validation-route-facts.md); see
``PRESETS`` for ``reference``, ``best`` and ``worst`` (Table 6). Regenerate the
built-in files with ``python -m ebus_mc.cycles.synth --builtin``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from .core import Cycle, CycleError

#: Bumped whenever the algorithm changes the output for the same factors and seed.
SYNTH_VERSION = 1
G_MPS2 = 9.81
ROLLING = 0.01            # f_r assumed in the driver's power and force budget (Table 3's value)
PLAN_DX_M = 1.0           # position grid of the speed planner
GRADE_STEP_M = 2.0        # spacing of the synthesized grade table
MIN_PLAN_ACCEL = 0.05     # the planner never lets the commanded acceleration fall below this
SLOWDOWN_HALF_WIDTH_M = 15.0
SLOWDOWN_CLEARANCE_M = 60.0

_STREAMS = {"stops": 0, "dwell": 1, "style": 2, "traffic": 3, "elevation": 4, "aux": 5, "slowdowns": 6}


class MissionFactorError(CycleError):
    """A mission factor is out of its range (message names the factor, the value and the range)."""


@dataclasses.dataclass(frozen=True)
class MissionFactors:
    """Everything that defines a synthesized mission. Defaults: the reference route (Espoo line 11).

    Sources: Table 2 of Vepsalainen et al. (2018) and
    ../shared/reference/validation-route-facts.md; the rest are assumptions,
    each tuned so that the reference seed reproduces those statistics (see
    cycles/README.md).
    """
    # --- route and stops
    route_length_km: float = 10.43            # validation-route-facts.md (Table 2: 10.4)
    stops_per_km: float = 18 / 10.43          # Table 2: 18 stops (the terminus counts as one)
    stop_spacing_cv: float = 0.5              # assumption: suburban stop spacing varies +-50 %
    min_stop_spacing_m: float = 150.0         # assumption
    dwell_mean_s: float = 13.0                # tuned: gives Table 2's 1548 s with the reference seed
    dwell_cv: float = 0.5                     # assumption
    dwell_min_s: float = 3.0                  # assumption: door open and close
    initial_standstill_s: float = 5.0         # assumption
    final_standstill_s: float = 5.0           # assumption
    target_mean_speed_kmh: float | None = None  # None: durations follow from the dwells
    # --- speed limits
    speed_limit_kmh: float = 40.0             # Sec. 3: suburb, 40 km/h
    zone_speed_kmh: float = 60.0              # Sec. 3: a short 60 km/h zone
    zone_length_km: float = 1.0               # assumption ("short")
    zone_start_km: float | None = None        # None: over the longest stop-to-stop stretch
    cruise_fraction: float = 0.983            # 59.0 km/h max in the 60 zone (Table 2)
    cruise_spread: float = 0.15               # assumption
    slowdowns_per_km: float = 1.25            # Table 2: 3 roundabouts + 0.96 turns/km on 10.4 km
    slowdown_kmh: float = 20.0                # assumption
    # --- traffic (the paper's device)
    traffic_level: float = 0.25               # tuned: 13 % standstill with the reference seed
    traffic_speed_kmh: float = 20.0           # assumption (the paper's 20 km/h)
    traffic_length_m: float | None = 250.0    # assumption; None = the whole stretch to the next stop
    traffic_pattern: str = "random"           # "random" or "periodic" (every k-th acceleration)
    # --- driving style
    accel_mps2: float = 1.67                  # Table 2 max acceleration
    decel_mps2: float = 2.57                  # Table 2 max deceleration
    accel_spread: float = 0.4                 # assumption: a driver's departures vary
    decel_spread: float = 0.65                # assumption: most braking is far gentler than the harshest
    jerk_mps3: float = 1.0                    # assumption: comfort jerk of a city bus
    power_to_mass_w_per_kg: float | None = 11.0   # assumption: the driver uses ~136 kW of the 207 kW on 12.4 t
    force_to_mass_n_per_kg: float | None = 2.4    # assumption: 2080 N m x 6.5 x 0.97 / 0.43 m / 12.4 t
    # --- elevation
    max_grade: float = 0.045                  # validation-route-facts.md: +4.5 % (signed grade amplitude)
    counter_grade_ratio: float = 0.048 / 0.045  # -4.8 % on the other sides
    net_rise_m: float = -1.0                  # validation-route-facts.md
    hills_per_km: float = 1.1                 # tuned: total climb about 60 m
    hill_length_m: float = 600.0              # tuned: total climb about 60 m (a whole hill, up + down)
    hill_grade_spread: float = 0.6            # assumption
    hill_taper: float = 1.0                   # smooth raised-cosine hills
    total_climb_m: float | None = None        # None: climb follows from grade x hill length
    elevation_band_m: tuple[float, float] | None = (-4.0, 8.0)  # validation-route-facts.md
    # --- auxiliary power (5 C, validation-route-facts.md)
    aux_mean_kw: float | None = 2.6
    aux_p5_kw: float = 0.3
    aux_p95_kw: float = 7.7
    aux_max_kw: float = 9.0
    aux_min_kw: float = 0.2                   # assumption: below the 5th percentile
    aux_correlation_s: float = 30.0           # assumption: HVAC on/off episodes of tens of seconds
    # --- output grid
    dt_s: float = 0.1

    def validate(self) -> "MissionFactors":
        """Raise MissionFactorError naming the factor, its value and the allowed range."""
        def need(name: str, ok: bool, expected: str) -> None:
            if not ok:
                raise MissionFactorError(f"mission factor '{name}' = {getattr(self, name)!r}: expected {expected}")

        def num(name: str) -> float:
            v = getattr(self, name)
            need(name, isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
                 and math.isfinite(float(v)), "a finite number")
            return float(v)

        need("route_length_km", 0.05 <= num("route_length_km") <= 500, "0.05 to 500 km")
        need("stops_per_km", 0 <= num("stops_per_km") <= 20, "0 to 20 per km")
        need("stop_spacing_cv", 0 <= num("stop_spacing_cv") <= 3, "0 to 3")
        need("min_stop_spacing_m", 0 <= num("min_stop_spacing_m"), ">= 0 m")
        need("dwell_mean_s", 0 <= num("dwell_mean_s") <= 3600, "0 to 3600 s")
        need("dwell_cv", 0 <= num("dwell_cv") <= 3, "0 to 3")
        need("dwell_min_s", 0 <= num("dwell_min_s"), ">= 0 s")
        need("initial_standstill_s", 0 <= num("initial_standstill_s"), ">= 0 s")
        need("final_standstill_s", 0 <= num("final_standstill_s"), ">= 0 s")
        if self.target_mean_speed_kmh is not None:
            need("target_mean_speed_kmh", 0 < num("target_mean_speed_kmh") <= 120, "None or 0 to 120 km/h")
        need("speed_limit_kmh", 5 <= num("speed_limit_kmh") <= 120, "5 to 120 km/h")
        need("zone_speed_kmh", 5 <= num("zone_speed_kmh") <= 120, "5 to 120 km/h")
        need("zone_length_km", 0 <= num("zone_length_km"), ">= 0 km")
        if self.zone_start_km is not None:
            need("zone_start_km", 0 <= num("zone_start_km") <= self.route_length_km, "None or on the route")
        need("cruise_fraction", 0.3 <= num("cruise_fraction") <= 1.1, "0.3 to 1.1")
        need("cruise_spread", 0 <= num("cruise_spread") < 0.7, "0 to 0.7")
        need("slowdowns_per_km", 0 <= num("slowdowns_per_km") <= 20, "0 to 20 per km")
        need("slowdown_kmh", 3 <= num("slowdown_kmh") <= 100, "3 to 100 km/h")
        need("traffic_level", 0 <= num("traffic_level") <= 1, "0 to 1 (share of accelerations capped)")
        need("traffic_speed_kmh", 3 <= num("traffic_speed_kmh") <= 120, "3 to 120 km/h")
        if self.traffic_length_m is not None:
            need("traffic_length_m", 0 < num("traffic_length_m"), "None or > 0 m")
        need("traffic_pattern", self.traffic_pattern in ("random", "periodic"), "'random' or 'periodic'")
        need("accel_mps2", 0.05 <= num("accel_mps2") <= 5, "0.05 to 5 m/s2")
        need("decel_mps2", 0.05 <= num("decel_mps2") <= 5, "0.05 to 5 m/s2")
        need("accel_spread", 0 <= num("accel_spread") < 1, "0 to < 1")
        need("decel_spread", 0 <= num("decel_spread") < 1, "0 to < 1")
        need("jerk_mps3", 0.1 <= num("jerk_mps3") <= 20, "0.1 to 20 m/s3")
        if self.power_to_mass_w_per_kg is not None:
            need("power_to_mass_w_per_kg", 1 <= num("power_to_mass_w_per_kg") <= 200, "None or 1 to 200 W/kg")
        if self.force_to_mass_n_per_kg is not None:
            need("force_to_mass_n_per_kg", 0.5 <= num("force_to_mass_n_per_kg") <= 10, "None or 0.5 to 10 N/kg")
        need("max_grade", abs(num("max_grade")) <= 0.3, "-0.3 to 0.3 (rise/run)")
        need("counter_grade_ratio", 0 < num("counter_grade_ratio") and
             abs(self.max_grade) * self.counter_grade_ratio <= 0.3, "> 0 with |max_grade| x ratio <= 0.3")
        num("net_rise_m")
        need("hills_per_km", 0 <= num("hills_per_km") <= 20, "0 to 20 per km")
        need("hill_length_m", 1 <= num("hill_length_m"), ">= 1 m")
        need("hill_grade_spread", 0 <= num("hill_grade_spread") < 1, "0 to < 1")
        need("hill_taper", 0 <= num("hill_taper") <= 1, "0 to 1")
        if self.total_climb_m is not None:
            need("total_climb_m", num("total_climb_m") >= max(self.net_rise_m, 0.0), ">= max(net_rise_m, 0)")
        if self.elevation_band_m is not None:
            b = self.elevation_band_m
            need("elevation_band_m", len(b) == 2 and b[0] <= min(0.0, self.net_rise_m) and
                 b[1] >= max(0.0, self.net_rise_m), "None or (low, high) around 0 and net_rise_m")
        if self.aux_mean_kw is not None:
            vals = [num(n) for n in ("aux_min_kw", "aux_p5_kw", "aux_p95_kw", "aux_max_kw")]
            need("aux_min_kw", 0 <= vals[0], ">= 0 kW")
            need("aux_p5_kw", vals[0] <= vals[1] <= vals[2] <= vals[3],
                 "aux_min_kw <= aux_p5_kw <= aux_p95_kw <= aux_max_kw")
            m = _aux_median(self)
            need("aux_mean_kw", vals[1] <= m <= vals[2],
                 f"a mean these quantiles allow (the implied median {m:.3g} kW must lie in [p5, p95])")
            need("aux_correlation_s", 0 < num("aux_correlation_s"), "> 0 s")
        need("dt_s", 0.001 <= num("dt_s") <= 1, "0.001 to 1 s")
        return self


# ---------------------------------------------------------------------------
# Presets: the built-in cycles
# ---------------------------------------------------------------------------

#: Net elevation change of the synthetic extremes (m): the calibration knobs.
#: Not published: the paper says only "extreme road-grade -15 % / +15 %" and
#: that the best case turns the worst case's hills downhill (Sec. 4.2). Chosen
#: against the model's energy with nominal parameters (targets: best 0.19,
#: worst 1.34 kWh/km); see cycles/README.md for the numbers they gave.
WORST_NET_RISE_M = 174.0
BEST_NET_RISE_M = -125.0
#: Seeds of the built-ins; best and worst share one so that their hills are mirror images.
REFERENCE_SEED = 11
EXTREMES_SEED = 2018

_EXTREMES_COMMON = dict(
    route_length_km=10.4,                 # Sec. 4.2: 10.4 km each
    stop_spacing_cv=0.35,                 # assumption: synthetic, more regular spacing
    dwell_cv=0.3,
    target_mean_speed_kmh=None,           # set per preset below (Table 6)
    zone_length_km=0.0,                   # Sec. 4.2: 20 km/h is "half of the nominal speed limit": 40 km/h
    cruise_fraction=1.0, cruise_spread=0.0,  # synthetic: at the limit
    slowdowns_per_km=0.0,                 # Fig 11: clean stop-to-stop profiles
    accel_spread=0.0, decel_spread=0.0,   # Sec. 4.2: constant accelerations and decelerations
    jerk_mps3=1.0,
    max_grade=0.15,                       # Table 6: extreme road grade +-15 %
    counter_grade_ratio=0.2,              # assumption: the other sides at 3 %
    hills_per_km=0.5, hill_length_m=600.0,  # assumption
    elevation_band_m=None,
)

PRESETS: dict[str, tuple[MissionFactors, int]] = {
    "reference": (MissionFactors(), REFERENCE_SEED),
    "worst": (MissionFactors(**{**_EXTREMES_COMMON,
                                "stops_per_km": 35 / 10.4,          # Table 6: 3.4 per km (35 on 10.4 km)
                                "target_mean_speed_kmh": 18.7,      # Table 6
                                "traffic_level": 0.5, "traffic_pattern": "periodic",  # every other acceleration
                                "traffic_speed_kmh": 20.0, "traffic_length_m": None,  # ... limited to 20 km/h
                                "accel_mps2": 1.0, "decel_mps2": 1.0,                 # Table 6
                                "power_to_mass_w_per_kg": 14.0,     # Sec. 4.2: at the bus's performance limit
                                "net_rise_m": WORST_NET_RISE_M}), EXTREMES_SEED),
    "best": (MissionFactors(**{**_EXTREMES_COMMON,
                               "stops_per_km": 9 / 10.4,            # Table 6: 0.85 per km (9 on 10.4 km)
                               "target_mean_speed_kmh": 31.2,       # Table 6
                               "traffic_level": 0.0,
                               "accel_mps2": 0.5, "decel_mps2": 0.5,                  # Table 6
                               "power_to_mass_w_per_kg": 11.0,      # steady driver (as the reference's)
                               "max_grade": -0.15,                  # the worst case's hills, downhill
                               "net_rise_m": BEST_NET_RISE_M}), EXTREMES_SEED),
}


def preset(name: str) -> tuple[MissionFactors, int]:
    """(factors, seed) of a built-in cycle."""
    try:
        return PRESETS[name]
    except KeyError:
        raise CycleError(f"unknown preset '{name}' (presets: {', '.join(PRESETS)})") from None


def builtin_command(name: str) -> str:
    return f"ebus-mc cycles synth --preset {name} --seed {PRESETS[name][1]} --out cycles/{name}.csv"


# ---------------------------------------------------------------------------
# Factor helpers for Monte Carlo sweeps
# ---------------------------------------------------------------------------

def factor_names() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(MissionFactors))


def factors_from_mapping(values: Mapping[str, Any], base: MissionFactors | None = None) -> MissionFactors:
    """``base`` with the given fields replaced; keys may be ``field`` or ``mission.field``."""
    base = base or MissionFactors()
    names = set(factor_names())
    kw = {}
    for k, v in values.items():
        field = k.split(".", 1)[1] if k.startswith("mission.") else k
        if field not in names:
            raise MissionFactorError(f"unknown mission factor '{k}' (known: {', '.join(sorted(names))})")
        if isinstance(v, np.generic):
            v = v.item()
        kw[field] = v
    return dataclasses.replace(base, **kw).validate()


def sample_seed(base_seed: int, sample: int) -> int:
    """The seed of sample i of a batch: base_seed + i (as ``noise.apply.mission_cycles`` does)."""
    return int(base_seed) + int(sample)


def synthesize_batch(rows: Iterable[Mapping[str, Any]], base_seed: int = 0,
                     base: MissionFactors | None = None) -> list[Cycle]:
    """One cycle per row of factor values; sample i uses ``sample_seed(base_seed, i)``."""
    return [synthesize(factors_from_mapping(r, base), seed=sample_seed(base_seed, i), name=f"mission-{i}")
            for i, r in enumerate(rows)]


# ---------------------------------------------------------------------------
# The synthesizer
# ---------------------------------------------------------------------------

def _rng(seed: int, stream: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(_STREAMS[stream],)))


def _unbiased_round(x: float, rng: np.random.Generator) -> int:
    x = round(float(x), 9)
    lo = math.floor(x)
    return int(lo + (1 if rng.random() < x - lo else 0))


def _stops(f: MissionFactors, length_m: int, rng: np.random.Generator) -> np.ndarray:
    n = max(_unbiased_round(f.stops_per_km * length_m / 1000.0, rng), 1)
    n = min(n, max(length_m // 20, 1))  # at least 20 m per stretch
    min_gap = min(f.min_stop_spacing_m, 0.5 * length_m / n)
    if n == 1:
        return np.array([length_m])
    if f.stop_spacing_cv > 0:
        share = rng.dirichlet(np.full(n, 1.0 / f.stop_spacing_cv ** 2))
    else:
        share = np.full(n, 1.0 / n)
    gaps = min_gap + (length_m - n * min_gap) * share
    pos = np.round(np.cumsum(gaps)).astype(int)
    pos[-1] = length_m
    for i in range(n - 2, -1, -1):  # keep them distinct and ordered after rounding
        pos[i] = min(pos[i], pos[i + 1] - 1)
    for i in range(n):
        pos[i] = max(pos[i], (pos[i - 1] if i else 0) + 1)
    return pos


def _dwells(f: MissionFactors, n: int, rng: np.random.Generator) -> np.ndarray:
    if n <= 0:
        return np.zeros(0)
    mean = f.dwell_mean_s
    lo = min(f.dwell_min_s, 0.5 * mean)
    if f.dwell_cv <= 0 or mean - lo <= 0:
        return np.full(n, mean)
    std = f.dwell_cv * mean
    shape = ((mean - lo) / std) ** 2
    scale = std ** 2 / (mean - lo)
    return lo + rng.gamma(shape, scale, size=n)


def _spread(n: int, spread: float, rng: np.random.Generator) -> np.ndarray:
    """Per-stretch multipliers in [1 - spread, 1]; one random stretch gets exactly 1."""
    m = 1.0 - spread * rng.random(n)
    m[int(rng.integers(n))] = 1.0
    return m


def _traffic(f: MissionFactors, n: int, rng: np.random.Generator) -> np.ndarray:
    u = rng.random(n)
    if f.traffic_pattern == "periodic":
        j = np.arange(n)
        eps = 1e-9
        return np.floor((j + 1) * f.traffic_level + eps) > np.floor(j * f.traffic_level + eps)
    return u < f.traffic_level


def _tukey(s: np.ndarray, taper: float) -> np.ndarray:
    w = np.ones_like(s)
    if taper <= 0:
        return w
    a = taper / 2.0
    left, right = s < a, s > 1.0 - a
    w[left] = 0.5 * (1.0 - np.cos(np.pi * s[left] / a))
    w[right] = 0.5 * (1.0 - np.cos(np.pi * (1.0 - s[right]) / a))
    return w


def _order_sides(up: np.ndarray, down: np.ndarray, band: tuple[float, float] | None,
                 rng: np.random.Generator, tries: int = 300) -> tuple[list[tuple[int, int]], bool]:
    """A sequence of (direction +1/-1, index) alternating ups and downs, inside ``band`` if possible."""
    best, best_excess = None, math.inf
    for _ in range(tries if band is not None else 1):
        ups, downs = list(rng.permutation(len(up))), list(rng.permutation(len(down)))
        direction = 1 if rng.random() < 0.5 else -1
        h, seq, excess = 0.0, [], 0.0
        while ups or downs:
            pool = ups if direction > 0 else downs
            if not pool:
                direction = -direction
                continue
            heights = up if direction > 0 else down
            choice = 0
            if band is not None:
                lo, hi = band
                viol = [max(lo - (h + direction * heights[i]), h + direction * heights[i] - hi, 0.0) for i in pool]
                ok = [k for k, v in enumerate(viol) if v <= 1e-9]
                if ok:
                    choice = ok[int(rng.integers(len(ok)))]
                else:
                    choice = int(np.argmin(viol))
                    excess += viol[choice]
            i = pool.pop(choice)
            h += direction * heights[i]
            seq.append((direction, i))
            direction = -direction
        if excess < best_excess:
            best, best_excess = seq, excess
        if excess <= 1e-9:
            break
    return best, best_excess <= 1e-9


def elevation_profile(f: MissionFactors, length_m: float, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(distance_m, grade, info) on a GRADE_STEP_M grid over [0, length_m] (step 4 of the module docstring)."""
    n_pts = max(int(math.ceil(length_m / GRADE_STEP_M)), 1) + 1
    x = np.linspace(0.0, length_m, n_pts)
    amp = abs(f.max_grade)
    sign = 1.0 if f.max_grade >= 0 else -1.0
    net = sign * f.net_rise_m          # net rise in the "steep sides go up" orientation
    taper_mean = 1.0 - f.hill_taper / 2.0
    info: dict[str, Any] = {}
    k = _unbiased_round(f.hills_per_km * length_m / 1000.0, rng)
    if amp == 0.0 or (k == 0 and net == 0.0):
        g = np.full(n_pts, f.net_rise_m / length_m)
        if abs(g[0]) > 0.3:
            raise MissionFactorError(f"mission factor 'net_rise_m' = {f.net_rise_m!r}: a grade of "
                                     f"{100 * g[0]:.1f} % on {length_m:.0f} m is beyond +-30 %")
        return x, g, info
    ratio = f.counter_grade_ratio
    k_up = k_dn = k
    if k == 0:  # no hills, but a net rise: one side in its direction
        k_up, k_dn = (1, 0) if net > 0 else (0, 1)
    peaks_up = amp * (1.0 - f.hill_grade_spread * rng.random(k_up))
    peaks_dn = amp * ratio * (1.0 - f.hill_grade_spread * rng.random(k_dn))
    if k_up:
        peaks_up[int(rng.integers(k_up))] = amp
    if k_dn:
        peaks_dn[int(rng.integers(k_dn))] = amp * ratio
    # hill i: an up and a down side of one height H_i over a whole-hill length l_i:
    # l_i = H_i / (taper_mean p_up) + H_i / (taper_mean p_dn)
    hill_len = f.hill_length_m * rng.uniform(0.5, 1.5, k)
    heights = (hill_len * taper_mean / (1.0 / peaks_up[:k] + 1.0 / peaks_dn[:k])) if k else np.zeros(0)
    if f.total_climb_m is not None and k:
        climb = f.total_climb_m if sign > 0 else f.total_climb_m + net   # in the internal orientation
        hill_climb = climb - max(net, 0.0)
        heights = heights * (hill_climb / heights.sum()) if heights.sum() > 0 else np.full(k, hill_climb / k)
    # the net rise goes onto the sides in its direction, in proportion to the hill heights
    net_up, net_dn = np.zeros(k_up), np.zeros(k_dn)
    share = (heights / heights.sum() if heights.sum() > 0 else np.full(k, 1.0 / k)) if k else np.ones(1)
    if net > 0:
        net_up = net * share
    elif net < 0:
        net_dn = -net * share
    hill_part = float((heights / (taper_mean * peaks_up[:k])).sum() + (heights / (taper_mean * peaks_dn[:k])).sum())
    net_part = float((net_up / (taper_mean * peaks_up)).sum() + (net_dn / (taper_mean * peaks_dn)).sum())
    if net_part > 0.9 * length_m:
        raise MissionFactorError(
            f"mission factor 'net_rise_m' = {f.net_rise_m!r} with max_grade = {f.max_grade!r} and "
            f"counter_grade_ratio = {ratio!r}: the net rise alone needs {net_part:.0f} m of a {length_m:.0f} m "
            f"route at those grades (steeper grades or a smaller net rise make it fit)")
    info["hills_scaled"] = 1.0
    if hill_part + net_part > 0.98 * length_m:  # the drawn hills do not fit: make them smaller, not steeper
        info["hills_scaled"] = (0.9 * length_m - net_part) / hill_part
        heights = heights * info["hills_scaled"]
    h_up = (heights if k else np.zeros(k_up)) + net_up
    h_dn = (heights if k else np.zeros(k_dn)) + net_dn
    len_up = h_up / (taper_mean * peaks_up)
    len_dn = h_dn / (taper_mean * peaks_dn)
    total_len = float(len_up.sum() + len_dn.sum())
    band = None
    if f.elevation_band_m is not None:
        lo, hi = (float(v) for v in f.elevation_band_m)
        band = (lo, hi) if sign > 0 else (-hi, -lo)
    seq, band_met = _order_sides(h_up, h_dn, band, rng)
    gaps = (length_m - total_len) * rng.dirichlet(np.full(len(seq) + 1, 2.0))
    g = np.zeros(n_pts)
    cursor = 0.0
    for (direction, i), gap in zip(seq, gaps[:-1]):
        cursor += gap
        ln, pk = (len_up[i], peaks_up[i]) if direction > 0 else (len_dn[i], peaks_dn[i])
        if ln > 0:
            inside = (x >= cursor) & (x <= cursor + ln)
            g[inside] += direction * pk * _tukey((x[inside] - cursor) / ln, f.hill_taper)
        cursor += ln
    info.update({"hill_sides": len(seq), "elevation_band_met": bool(band_met) if band is not None else None})
    return x, sign * g, info


def _aux_median(f: MissionFactors) -> float:
    """The median that makes the mean of the piecewise linear quantile function aux_mean_kw."""
    lo, p5, p95, hi = f.aux_min_kw, f.aux_p5_kw, f.aux_p95_kw, f.aux_max_kw
    rest = 0.025 * (lo + p5) + 0.225 * p5 + 0.225 * p95 + 0.025 * (p95 + hi)
    return (float(f.aux_mean_kw) - rest) / 0.45


def aux_profile(f: MissionFactors, n: int, dt_s: float, rng: np.random.Generator) -> np.ndarray | None:
    """Auxiliary power (W) on n samples (step 5 of the module docstring)."""
    if f.aux_mean_kw is None:
        return None
    from scipy.signal import lfilter

    phi = math.exp(-dt_s / f.aux_correlation_s)
    eps = rng.standard_normal(n)
    z0 = rng.standard_normal()
    z, _ = lfilter([math.sqrt(1.0 - phi * phi)], [1.0, -phi], eps, zi=[phi * z0])
    ranks = np.empty(n, dtype=float)
    ranks[np.argsort(z, kind="stable")] = np.arange(n)
    u = ranks / max(n - 1, 1)
    knots_u = [0.0, 0.05, 0.5, 0.95, 1.0]
    knots_kw = [f.aux_min_kw, f.aux_p5_kw, _aux_median(f), f.aux_p95_kw, f.aux_max_kw]
    return np.interp(u, knots_u, knots_kw) * 1000.0


def _plan_stretch(vlim: list[float], grade: list[float], i0: int, i1: int, accel: float, decel: float,
                  power: float | None, force: float | None) -> list[float]:
    """Speeds at grid points i0..i1 from standstill to standstill (forward accel, backward brake passes)."""
    n = i1 - i0
    v = [0.0] * (n + 1)
    dx = PLAN_DX_M
    for k in range(n):
        vk = v[k]
        load = G_MPS2 * (grade[i0 + k] + ROLLING)
        a = accel
        if power is not None and vk > 0.0:
            a = min(a, power / vk - load)
        if force is not None:
            a = min(a, force - load)
        if a < MIN_PLAN_ACCEL:
            a = MIN_PLAN_ACCEL
        nv = math.sqrt(vk * vk + 2.0 * a * dx)
        lim = vlim[i0 + k + 1]
        v[k + 1] = nv if nv < lim else lim
    v[n] = 0.0
    two_d_dx = 2.0 * decel * dx
    for k in range(n - 1, 0, -1):
        b = math.sqrt(v[k + 1] * v[k + 1] + two_d_dx)
        if b < v[k]:
            v[k] = b
    v[0] = 0.0
    return v


def _stretch_times(v: list[float]) -> np.ndarray:
    """Time at each grid point of a stretch (constant acceleration in every cell)."""
    va = np.asarray(v)
    s = va[1:] + va[:-1]
    dt = np.where(s > 0, 2.0 * PLAN_DX_M / np.where(s > 0, s, 1.0), 0.0)
    return np.concatenate([[0.0], np.cumsum(dt)])


def synthesize(factors: MissionFactors | None = None, seed: int = 0, name: str | None = None) -> Cycle:
    """A synthetic mission for ``factors`` (default: the reference route), deterministic for ``seed``."""
    f = (factors or MissionFactors()).validate()
    seed = int(seed)
    if seed < 0:
        raise MissionFactorError(f"seed = {seed}: expected an integer >= 0")
    length_m = int(round(f.route_length_km * 1000.0))
    xg = np.arange(length_m + 1, dtype=float) * PLAN_DX_M

    # 4. elevation first: the planner needs the grade for its power budget
    gx, grade_tab, elev_info = elevation_profile(f, float(length_m), _rng(seed, "elevation"))
    grade = np.interp(xg, gx, grade_tab)

    # 1. stops and dwells
    stops = _stops(f, length_m, _rng(seed, "stops"))
    n = stops.size
    starts = np.concatenate([[0], stops[:-1]])
    dwell_planned = _dwells(f, n - 1, _rng(seed, "dwell"))

    # 2. speed limits by position
    zone = None
    if f.zone_length_km > 0 and f.zone_speed_kmh > f.speed_limit_kmh:
        zlen = min(f.zone_length_km * 1000.0, float(length_m))
        if f.zone_start_km is None:
            j = int(np.argmax(stops - starts))
            z0 = 0.5 * (starts[j] + stops[j]) - 0.5 * zlen
        else:
            z0 = f.zone_start_km * 1000.0
        z0 = float(np.clip(z0, 0.0, length_m - zlen))
        zone = (z0, z0 + zlen)
    limit = np.full(xg.size, f.speed_limit_kmh / 3.6)
    if zone is not None:
        limit[(xg >= zone[0]) & (xg <= zone[1])] = f.zone_speed_kmh / 3.6
    seg_of_x = np.clip(np.searchsorted(stops, xg, side="left"), 0, n - 1)

    style = _rng(seed, "style")
    acc_m = _spread(n, f.accel_spread, style)
    dec_m = _spread(n, f.decel_spread, style)
    cruise_m = 1.0 - f.cruise_spread * style.random(n)
    if zone is not None:
        cruise_m[seg_of_x[int(round(0.5 * (zone[0] + zone[1])))]] = 1.0
    else:
        cruise_m[int(np.argmax(stops - starts))] = 1.0
    vlim = limit * f.cruise_fraction * cruise_m[seg_of_x]

    capped = _traffic(f, n, _rng(seed, "traffic"))
    for j in np.flatnonzero(capped):
        end = stops[j] if f.traffic_length_m is None else min(stops[j], starts[j] + f.traffic_length_m)
        sl = slice(int(starts[j]), int(math.floor(end)) + 1)
        vlim[sl] = np.minimum(vlim[sl], f.traffic_speed_kmh / 3.6)

    srng = _rng(seed, "slowdowns")
    n_slow = _unbiased_round(f.slowdowns_per_km * length_m / 1000.0, srng)
    slowdowns = []
    for _ in range(n_slow):
        for _try in range(50):
            p = float(srng.uniform(0.0, length_m))
            if np.min(np.abs(np.concatenate([[0.0], stops]) - p)) >= SLOWDOWN_CLEARANCE_M:
                break
        else:
            continue
        vs = f.slowdown_kmh / 3.6 * float(srng.uniform(0.75, 1.25))
        sl = (xg >= p - SLOWDOWN_HALF_WIDTH_M) & (xg <= p + SLOWDOWN_HALF_WIDTH_M)
        vlim[sl] = np.minimum(vlim[sl], vs)
        slowdowns.append(round(p, 1))

    if f.power_to_mass_w_per_kg is not None:  # a climb or a descent the bus's power cannot hold
        load = G_MPS2 * np.abs(grade + np.where(grade >= 0, ROLLING, -ROLLING))
        steep = np.abs(grade) > ROLLING
        cap = np.where(steep, f.power_to_mass_w_per_kg / np.maximum(load, 1e-6), np.inf)
        vlim = np.minimum(vlim, np.maximum(cap, 1.0))

    # 3. plan each stretch, then time
    vlim_l, grade_l = vlim.tolist(), grade.tolist()
    power, force = f.power_to_mass_w_per_kg, f.force_to_mass_n_per_kg
    motions = []
    for j in range(n):
        v = _plan_stretch(vlim_l, grade_l, int(starts[j]), int(stops[j]), f.accel_mps2 * acc_m[j],
                          f.decel_mps2 * dec_m[j], power, force)
        motions.append((_stretch_times(v), np.asarray(v)))
    motion_s = float(sum(m[0][-1] for m in motions))

    # the moving average (step 3) takes half its width off each side of every standstill and
    # spreads the motion over it: the dwells get that time added back, so it counts as motion
    dt = f.dt_s
    half = int(round(max(f.accel_mps2, f.decel_mps2) / f.jerk_mps3 / (2.0 * dt)))
    width = 2 * half + 1
    pad = half * dt
    dwell = dwell_planned.copy()
    final_s = f.final_standstill_s
    if f.target_mean_speed_kmh is not None:
        total = length_m / (f.target_mean_speed_kmh / 3.6)
        need = total - motion_s - 2 * n * pad - f.initial_standstill_s - f.final_standstill_s
        if need < 0:
            raise MissionFactorError(
                f"mission factor 'target_mean_speed_kmh' = {f.target_mean_speed_kmh!r}: too fast; driving alone "
                f"takes {motion_s:.0f} s, a mean of {length_m / motion_s * 3.6:.1f} km/h before any dwell")
        if dwell.size and dwell.sum() > 0:
            dwell = dwell * (need / dwell.sum())
        elif dwell.size:
            dwell = np.full(dwell.size, need / dwell.size)
        else:
            final_s += need

    knots_t, knots_v = [np.array([0.0])], [np.array([0.0])]
    now = f.initial_standstill_s + pad
    for j, (tm, vm) in enumerate(motions):
        knots_t.append(now + tm)
        knots_v.append(vm)
        now += tm[-1]
        rest = (dwell[j] + 2 * pad) if j < n - 1 else (final_s + pad)
        now += rest
        knots_t.append(np.array([now]))
        knots_v.append(np.array([0.0]))
    kt, kv = np.concatenate(knots_t), np.concatenate(knots_v)
    keep = np.concatenate([[True], np.diff(kt) > 1e-12])
    kt, kv = kt[keep], kv[keep]
    n_t = int(math.ceil(kt[-1] / dt - 1e-9)) + 1
    t = np.round(np.arange(n_t) * dt, 9)
    v_raw = np.interp(t, kt, kv, right=0.0)
    speed = np.convolve(v_raw, np.full(width, 1.0 / width), mode="same") if width > 1 else v_raw
    speed[speed < 1e-9] = 0.0
    speed[0] = speed[-1] = 0.0

    from .stats import stop_episodes

    stop = np.zeros(n_t, dtype=bool)
    for i0, _ in stop_episodes(t, speed):
        stop[i0] = True

    aux = aux_profile(f, n_t, dt, _rng(seed, "aux"))
    meta = {
        "synth_version": SYNTH_VERSION,
        "seed": seed,
        "factors": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(f).items()},
        "stop_positions_m": [int(s) for s in stops],
        "traffic_capped_stretches": [int(j) for j in np.flatnonzero(capped)],
        "speed_zone_m": [round(zone[0], 1), round(zone[1], 1)] if zone is not None else None,
        "slowdown_positions_m": slowdowns,
        "smoothing_window_s": round(width * dt, 6),
        **elev_info,
    }
    return Cycle(name=name or "synthetic", time_s=t, speed_mps=speed, grade_distance_m=gx, grade=grade_tab,
                 aux_power_w=aux, stop=stop, source=f"ebus_mc.cycles.synth.synthesize(seed={seed})",
                 synthesized=True, meta=meta)


def synthesize_preset(name: str, seed: int | None = None) -> Cycle:
    """A built-in preset's cycle (its own seed unless one is given)."""
    factors, default_seed = preset(name)
    s = default_seed if seed is None else int(seed)
    c = synthesize(factors, s, name=name)
    src = builtin_command(name) if s == default_seed else f"ebus-mc cycles synth --preset {name} --seed {s}"
    return dataclasses.replace(c, source=src, meta={**c.meta, "preset": name})


def write_builtins(out_dir: str | Path | None = None, names: Iterable[str] | None = None) -> list[Path]:
    """Regenerate the built-in cycle files (default: the repository's cycles/ folder)."""
    from .io import repo_cycles_dir, save_cycle

    d = Path(out_dir) if out_dir is not None else repo_cycles_dir()
    written = []
    for name in (names or PRESETS):
        written += save_cycle(synthesize_preset(name), d / f"{name}.csv")
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ebus_mc.cycles.synth", description=__doc__.split("\n")[0])
    ap.add_argument("--builtin", action="store_true", help="regenerate every built-in cycle file")
    ap.add_argument("--out-dir", default=None, help="folder for --builtin (default: the repository's cycles/)")
    ap.add_argument("--preset", default=None, help=f"one of {', '.join(PRESETS)}")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--out", default=None, help="output .csv or .parquet")
    a = ap.parse_args(argv)
    if a.builtin:
        for p in write_builtins(a.out_dir):
            print(p)
        return 0
    if not a.out:
        ap.error("--out is required unless --builtin")
    from .io import save_cycle

    c = synthesize_preset(a.preset, a.seed) if a.preset else synthesize(MissionFactors(), a.seed or 0)
    for p in save_cycle(c, a.out):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
