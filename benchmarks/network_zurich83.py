"""How well a schedule-made trip reproduces the measured one: the zurich-83 feed against its ZTBus mission.

The zurich-83 feed's stop times are the measured times of the ZTBus mission B183_2021-07-26 (one block of
5 trips). For each trip this script compares the measured trace (cut at the trip's first departure and last
arrival) with schedule-made missions (``network.missions.schedule_mission``, the ztbus-zurich spec's driving
style, 10 seeds): driving statistics (``cycles.stats``), and energy per km of ztbus-19m at the trip's
measured mean temperature and passengers, beside the measured energy and the model on the measured speed.

    PYTHONPATH=src python benchmarks/network_zurich83.py [--out FILE.json]

Needs ../shared/data (ZTBus and the GTFS feeds). Prints one table; --out writes the numbers as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
MISSION = SHARED / "ztbus" / "B183_2021-07-26_03-53-27_2021-07-26_07-18-47.csv"
FEED = SHARED / "gtfs" / "zurich-83"
UTC_OFFSET_S = 2 * 3600   # CEST on 2021-07-26: the feed's times are local, the mission's UTC


def stats_of(t, v) -> dict:
    from ebus_mc.cycles.stats import driving_stats, stop_episodes

    t = np.asarray(t) - t[0]
    d = float(np.trapezoid(v, t))
    out = {"duration_s": float(t[-1]), "distance_km": d / 1000.0, "mean_speed_kmh": d / t[-1] * 3.6,
           "max_speed_kmh": float(np.max(v) * 3.6), "stops_per_km": len(stop_episodes(t, v)) / (d / 1000.0),
           "standstill_share": float(np.mean(v < 0.1))}
    ds = driving_stats(t, v)
    out.update({k: ds[k] for k in ("mean_accel_mps2", "mean_decel_mps2", "p95_accel_mps2", "rpa_mps2", "ki_per_km")})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--seeds", type=int, default=10)
    a = ap.parse_args(argv)
    if not MISSION.is_file() or not FEED.is_dir():
        print(f"needs {MISSION} and {FEED}", file=sys.stderr)
        return 2
    import ebus_mc
    from ebus_mc.cycles.missions import load_mission
    from ebus_mc.networks import import_feed
    from ebus_mc.networks.missions import schedule_mission
    from ebus_mc.networks.sweep import network_spec
    from ebus_mc.noise.spec import load_spec
    from ebus_mc.params import load_params
    from ebus_mc.measured.validate import validate

    net = import_feed(FEED, elevation_csv=FEED / "shape_elevation.csv")
    _, style, _ = network_spec(load_spec("ztbus-zurich"))
    from ebus_mc.networks.sweep import spec_schedule

    sch = spec_schedule(load_spec("ztbus-zurich"))   # as a sweep: the road limit, the [schedule] table
    mission = load_mission(MISSION)
    params = load_params(vehicle="ztbus-19m")
    t0_local = (mission.meta["time_unix_start"] + UTC_OFFSET_S) % 86400
    rows = []
    for _, trip in net.trips.iterrows():
        w0, w1 = trip["start_s"] - t0_local, trip["end_s"] - t0_local
        sel = (mission.time_s >= w0) & (mission.time_s <= w1)
        meas = stats_of(mission.time_s[sel], mission.speed_mps[sel])
        temp = float(np.nanmean(mission.channels["ambient_temperature_c"][sel]))
        pax = float(np.nanmean(mission.channels["passengers"][sel]))
        v = validate(mission, params, start_s=float(w0), end_s=float(w1))
        made, e_made = [], []
        for s in range(a.seeds):
            c = schedule_mission(net, trip["trip_id"], style, seed=s, schedule=sch, params=params)
            made.append(stats_of(c.time_s, c.speed_mps))
            r = ebus_mc.simulate(c, "ztbus-19m", {"environment.ambient_temperature_c": temp, "vehicle.passengers": pax},
                                 trace=False)
            e_made.append(float(r.scalars["energy_per_km_kwh"]))
        med = {k: float(np.median([m[k] for m in made])) for k in made[0]}
        rows.append({"trip_id": trip["trip_id"], "direction_id": int(trip["direction_id"]), "ambient_c": temp,
                     "passengers": pax, "measured": meas, "schedule_made_median": med,
                     "measured_kwh_per_km": v["measured_kwh_per_km"],
                     "model_on_measured_speed_kwh_per_km": v["simulated_kwh_per_km"],
                     "model_on_schedule_made_kwh_per_km": {"median": float(np.median(e_made)),
                                                           "p5": float(np.quantile(e_made, 0.05)),
                                                           "p95": float(np.quantile(e_made, 0.95))}})
    keys = ["duration_s", "mean_speed_kmh", "max_speed_kmh", "stops_per_km", "standstill_share", "rpa_mps2",
            "ki_per_km"]
    print("trip dir | " + " | ".join(f"{k} meas/made" for k in keys) + " | kWh/km meas / model(meas) / model(made)")
    for r in rows:
        m, s = r["measured"], r["schedule_made_median"]
        print(f"{r['trip_id'][-3:]} {r['direction_id']} | " + " | ".join(f"{m[k]:.3g}/{s[k]:.3g}" for k in keys)
              + f" | {r['measured_kwh_per_km']:.3f} / {r['model_on_measured_speed_kwh_per_km']:.3f} / "
                f"{r['model_on_schedule_made_kwh_per_km']['median']:.3f}")
    if a.out:
        a.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
