"""Route statistics of a cycle: the paper's Table 2 quantities and a few more.

Definitions (kept simple so that they can be checked by hand):

- ``duration_s``: last time minus first time.
- ``distance_km``: trapezoid integral of the speed command.
- ``mean_speed_kmh``: distance / duration, standstill included (Table 2's
  24.2 km/h is 10.4 km / 1548 s).
- ``max_accel_mps2`` / ``max_decel_mps2``: the largest forward difference
  (v[i+1] - v[i]) / (t[i+1] - t[i]) between consecutive samples, unsmoothed,
  and the largest braking one reported as a positive magnitude. On a 10 Hz
  cycle this is the 10 Hz value; on a 1 Hz file it is the 1 s mean.
- Standstill: speed below ``STANDSTILL_MPS`` (0.1 m/s = 0.36 km/h).
- ``stops``: the number of standstill episodes (one or more consecutive
  standstill samples) that the bus reaches after moving at least
  ``MIN_TRAVEL_M`` (5 m) since the previous standstill or since the start.
  The standstill the cycle starts in is NOT a stop; a final standstill at the
  end IS one (arriving at the terminus). A creep of less than 5 m between
  two standstills (queue jitter) does not make a new stop.
- ``stops_per_km``: stops / distance_km.
- ``standstill_share``: the share of time in intervals whose both ends are at
  standstill.
- ``mean_dwell_s``: the mean length of the stops' standstill episodes, leaving
  out a final one that the cycle's end cuts short (NaN without such stops).
- Elevation keys: from the grade table integrated over position
  (``Cycle.elevation_m``), over the driven part of the route [0, distance]:
  ``elevation_min_m``, ``elevation_max_m`` (relative to the start),
  ``elevation_net_m`` (end minus start), ``total_climb_m`` (sum of rises),
  ``min_grade`` and ``max_grade`` (rise/run, fractions, not percent).
- Aux keys (only when the cycle has an aux trace): sample mean, 5th and 95th
  percentile and maximum, in kW.

Driving statistics (``driving_stats``; the definitions of
../shared/reference/validation-route-facts.md, so that a cycle can be compared
with the measured trips of the reference route). The speed is interpolated
linearly to a 1 s grid from the first time on (``DRIVING_DT_S``), the
acceleration ``a_i`` is the central difference ``(v_{i+1} - v_{i-1}) / 2 s``
(one-sided at the two ends). Each 1 s sample is one of four states:
standstill ``v < 0.1 m/s`` (whatever ``a``), else accelerating ``a > 0.1
m/s2``, decelerating ``a < -0.1 m/s2``, else cruising.

- ``share_accel``, ``share_decel``, ``share_cruise``, ``share_standstill``:
  the share of samples in each state (they sum to 1).
- ``mean_accel_mps2`` / ``p95_accel_mps2``: mean and 95th percentile
  (``numpy.percentile``, linear) of ``a`` over the accelerating samples;
  ``mean_decel_mps2`` / ``p95_decel_mps2`` the same of ``-a`` over the
  decelerating ones (positive magnitudes). NaN without such samples.
- ``rpa_mps2``: relative positive acceleration, ``sum(v_i max(a_i, 0)) 1 s /
  D``, ``D`` the trapezoid distance of the 1 s trace.
- ``pke_mps2``: positive kinetic energy, ``sum(max(v_{i+1}^2 - v_i^2, 0)) /
  D``.
- ``aero_speed2_m2ps2``: aerodynamic speed squared, ``sum(v_i^3) 1 s / D``.
- ``ki_per_km``: kinematic intensity (O'Keefe et al. 2007), the
  characteristic acceleration ``PKE / 2`` (the positive kinetic-energy steps
  per unit mass and distance; speed only, no elevation term) over the
  aerodynamic speed squared, per km (x 1000).
- ``standstill_events``: the number of maximal runs of standstill samples
  (the initial and the final one included); ``standstill_median_s`` /
  ``standstill_mean_s``: median and mean of their lengths, each sample
  counting 1 s.
"""

from __future__ import annotations

import math

import numpy as np

from .core import Cycle, cumulative_distance_m

STANDSTILL_MPS = 0.1
MIN_TRAVEL_M = 5.0

DRIVING_DT_S = 1.0         # grid of the driving statistics
ACCEL_THRESHOLD_MPS2 = 0.1  # |a| above this: accelerating or decelerating

#: The keys of ``driving_stats``, in order.
DRIVING_KEYS = ("share_accel", "share_decel", "share_cruise", "share_standstill", "mean_accel_mps2",
                "mean_decel_mps2", "p95_accel_mps2", "p95_decel_mps2", "rpa_mps2", "pke_mps2",
                "aero_speed2_m2ps2", "ki_per_km", "standstill_events", "standstill_median_s",
                "standstill_mean_s")

#: The keys docs/INTERFACES.md promises (Table 2), in order.
TABLE2_KEYS = ("duration_s", "distance_km", "mean_speed_kmh", "max_speed_kmh", "stops", "stops_per_km",
               "max_accel_mps2", "max_decel_mps2")


def standstill_episodes(time_s: np.ndarray, speed_mps: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) sample indices of each maximal run of standstill samples."""
    still = np.asarray(speed_mps) < STANDSTILL_MPS
    if not still.any():
        return []
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def stop_episodes(time_s: np.ndarray, speed_mps: np.ndarray) -> list[tuple[int, int]]:
    """The standstill episodes that count as stops (see the module docstring)."""
    dist = cumulative_distance_m(time_s, speed_mps)
    out = []
    last_still_pos = 0.0
    for i0, i1 in standstill_episodes(time_s, speed_mps):
        if i0 == 0:  # the initial standstill
            last_still_pos = dist[i1]
            continue
        if dist[i0] - last_still_pos >= MIN_TRAVEL_M:
            out.append((i0, i1))
        elif out:  # jitter: merge into the previous stop
            out[-1] = (out[-1][0], i1)
        last_still_pos = dist[i1]
    return out


def elevation_stats(cycle: Cycle, distance_m: float | None = None) -> dict[str, float]:
    x, h = cycle.elevation_m()
    g = np.asarray(cycle.grade, dtype=float)
    d = cycle.distance_m if distance_m is None else float(distance_m)
    if x.size == 0:
        return {"elevation_min_m": 0.0, "elevation_max_m": 0.0, "elevation_net_m": 0.0, "total_climb_m": 0.0,
                "min_grade": 0.0, "max_grade": 0.0}
    inside = x < d
    xs = np.concatenate([x[inside], [d]])
    hs = np.interp(xs, x, h)
    if d > x[-1]:  # the last grade holds beyond the table
        hs[-1] = h[-1] + g[-1] * (d - x[-1])
    gs = np.concatenate([g[inside], [np.interp(d, x, g)]])
    rises = np.diff(hs)
    return {
        "elevation_min_m": float(min(hs.min(), 0.0)),
        "elevation_max_m": float(max(hs.max(), 0.0)),
        "elevation_net_m": float(hs[-1] - hs[0]),
        "total_climb_m": float(rises[rises > 0].sum()),
        "min_grade": float(gs.min()),
        "max_grade": float(gs.max()),
    }


def driving_stats(time_s: np.ndarray, speed_mps: np.ndarray) -> dict[str, float]:
    """The driving statistics of the module docstring for a speed trace."""
    t = np.asarray(time_s, dtype=float)
    v_in = np.asarray(speed_mps, dtype=float)
    n = int(math.floor((t[-1] - t[0]) / DRIVING_DT_S + 1e-9)) + 1
    grid = t[0] + DRIVING_DT_S * np.arange(n)
    v = np.interp(grid, t, v_in)
    a = np.gradient(v, DRIVING_DT_S) if n > 1 else np.zeros(n)
    still = v < STANDSTILL_MPS
    acc = ~still & (a > ACCEL_THRESHOLD_MPS2)
    dec = ~still & (a < -ACCEL_THRESHOLD_MPS2)
    cruise = ~still & ~acc & ~dec
    dist = float(np.trapezoid(v, dx=DRIVING_DT_S)) if n > 1 else 0.0

    def per_m(x: float) -> float:
        return x / dist if dist > 0 else math.nan

    def mean(x: np.ndarray) -> float:
        return float(x.mean()) if x.size else math.nan

    def p95(x: np.ndarray) -> float:
        return float(np.percentile(x, 95)) if x.size else math.nan

    rpa = per_m(float(np.sum(v * np.maximum(a, 0.0))) * DRIVING_DT_S)
    pke = per_m(float(np.sum(np.maximum(np.diff(v * v), 0.0))))
    aero = per_m(float(np.sum(v ** 3)) * DRIVING_DT_S)
    runs = np.array([i1 - i0 + 1 for i0, i1 in standstill_episodes(grid, v)], dtype=float) * DRIVING_DT_S
    return {
        "share_accel": float(acc.mean()),
        "share_decel": float(dec.mean()),
        "share_cruise": float(cruise.mean()),
        "share_standstill": float(still.mean()),
        "mean_accel_mps2": mean(a[acc]),
        "mean_decel_mps2": mean(-a[dec]),
        "p95_accel_mps2": p95(a[acc]),
        "p95_decel_mps2": p95(-a[dec]),
        "rpa_mps2": rpa,
        "pke_mps2": pke,
        "aero_speed2_m2ps2": aero,
        "ki_per_km": (0.5 * pke / aero * 1000.0) if aero > 0 else math.nan,
        "standstill_events": int(runs.size),
        "standstill_median_s": float(np.median(runs)) if runs.size else math.nan,
        "standstill_mean_s": mean(runs),
    }


def cycle_stats(cycle: Cycle) -> dict[str, float]:
    """Table 2 statistics plus standstill, dwell, elevation, grade, driving and aux keys (module docstring)."""
    t = np.asarray(cycle.time_s, dtype=float)
    v = np.asarray(cycle.speed_mps, dtype=float)
    duration = float(t[-1] - t[0])
    dist_m = float(cumulative_distance_m(t, v)[-1])
    dt = np.diff(t)
    acc = np.diff(v) / dt if t.size > 1 else np.zeros(0)
    stops = stop_episodes(t, v)
    n_stops = len(stops)
    still_interval = (v[1:] < STANDSTILL_MPS) & (v[:-1] < STANDSTILL_MPS)
    dwells = [t[i1] - t[i0] for i0, i1 in stops if i1 < t.size - 1]
    km = dist_m / 1000.0
    out: dict[str, float] = {
        "duration_s": duration,
        "distance_km": km,
        "mean_speed_kmh": (dist_m / duration * 3.6) if duration > 0 else 0.0,
        "max_speed_kmh": float(v.max() * 3.6),
        "stops": int(n_stops),
        "stops_per_km": (n_stops / km) if km > 0 else math.nan,
        "max_accel_mps2": float(max(acc.max(), 0.0)) if acc.size else 0.0,
        "max_decel_mps2": float(max(-acc.min(), 0.0)) if acc.size else 0.0,
        "standstill_share": float(dt[still_interval].sum() / duration) if duration > 0 else 0.0,
        "mean_dwell_s": float(np.mean(dwells)) if dwells else math.nan,
    }
    out.update(elevation_stats(cycle, dist_m))
    out.update(driving_stats(t, v))
    if cycle.aux_power_w is not None:
        aux_kw = np.asarray(cycle.aux_power_w, dtype=float) / 1000.0
        out.update({"aux_mean_kw": float(aux_kw.mean()), "aux_p5_kw": float(np.percentile(aux_kw, 5)),
                    "aux_p95_kw": float(np.percentile(aux_kw, 95)), "aux_max_kw": float(aux_kw.max())})
    return out


__all__ = ["cycle_stats", "driving_stats", "elevation_stats", "stop_episodes", "standstill_episodes", "TABLE2_KEYS",
           "DRIVING_KEYS", "DRIVING_DT_S", "ACCEL_THRESHOLD_MPS2",
           "STANDSTILL_MPS", "MIN_TRAVEL_M"]


# ---------------------------------------------------------------------------------------------------------
# measured missions (noise_specs/ztbus-zurich.toml says which numbers come from route_statistics)
# ---------------------------------------------------------------------------------------------------------

def mission_summary(cycle: Cycle) -> dict[str, float]:
    """Measured figures of a mission: distance, duration and the measured electric energy (trapezoidal)."""
    ch = cycle.channels or {}
    t = cycle.time_s
    dist_km = cycle.distance_m / 1000.0
    out = {"distance_km": dist_km, "duration_s": cycle.duration_s}
    if "measured_power_w" in ch:
        p = ch["measured_power_w"]
        pos, neg = np.maximum(p, 0.0), np.minimum(p, 0.0)
        j = lambda x: float(np.trapezoid(x, t)) / 3.6e6
        out.update(measured_energy_kwh=j(p), measured_positive_kwh=j(pos), measured_recuperated_kwh=-j(neg),
                   measured_kwh_per_km=j(p) / max(dist_km, 1e-9))
    for key in ("passengers", "ambient_temperature_c", "grid_available"):
        if key in ch:
            out[f"mean_{key}"] = float(np.mean(ch[key]))
    return out




def route_statistics(cycle: Cycle, layover_s: float = 120.0) -> dict[str, float]:
    """Route and stop statistics of a measured mission: stops (a standstill, with or without a door opening,
    shorter than ``layover_s``) per km and their mean duration and spread, terminus layovers (longer
    standstills with the doors open) per km, speeds, the 1 s acceleration extremes and the climb per km."""
    t, v = cycle.time_s, cycle.speed_mps
    still = v < 0.3
    door = (cycle.channels or {}).get("door_open", np.zeros_like(v))
    runs, i = [], 0
    while i < v.size:
        if still[i]:
            j = i
            while j < v.size and still[j]:
                j += 1
            runs.append((float(t[min(j, v.size - 1)] - t[i]), bool(door[i:j].max() > 0.5)))
            i = j
        else:
            i += 1
    km = cycle.distance_m / 1000.0
    stops = np.array([d for d, _ in runs if d <= layover_s])
    layovers = np.array([d for d, o in runs if d > layover_s and o])
    a = np.diff(v) / np.diff(t)
    elev = (cycle.channels or {}).get("elevation_m")
    climb = float(np.sum(np.maximum(np.diff(elev), 0.0))) if elev is not None else 0.0
    moving = v > 0.3
    return {"distance_km": km, "stops_per_km": stops.size / km, "dwell_mean_s": float(stops.mean()),
            "dwell_cv": float(stops.std() / stops.mean()), "layover_s_per_km": float(layovers.sum()) / km,
            "layovers": int(layovers.size), "max_speed_kmh": float(3.6 * v.max()),
            "p95_moving_speed_kmh": float(3.6 * np.percentile(v[moving], 95)),
            "max_accel_mps2": float(a.max()), "max_decel_mps2": float(-a.min()), "climb_m_per_km": climb / km,
            "p95_abs_grade": float(np.percentile(np.abs(cycle.grade), 95))}
