"""Step-size study of the semi-implicit integrator against RK4 at 1 ms (docs/model.md, README).

    .venv/bin/python benchmarks/step_study.py [--cycles reference,best,worst,...] [--out FILE.json]

Runs the nominal bus on each cycle with RK4 at 1 ms (the reference solution)
and the semi-implicit integrator at 1, 5, 10, 20, 40 (default), 50 and 100 ms,
and prints energy per km, peak power, final SOC, energy-balance residual and
the differences from RK4. Default cycles: the built-in reference, best and
worst, plus ADVISOR's Manhattan, Orange County and New York Bus cycles from
../shared/cycles when that folder is there (real driving: harder transients
than the synthesized cycles). About 1 min on 2 cores.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ebus_mc import model
from ebus_mc.cycles.io import load_cycle
from ebus_mc.params import load_params

STEPS_S = (0.001, 0.005, 0.01, 0.02, 0.04, 0.05, 0.1)
ADVISOR = ("CYC_MANHATTAN.csv", "CYC_OCC.csv", "CYC_NewYorkBus.csv")
KEYS = ("energy_per_km_kwh", "net_battery_energy_kwh", "peak_power_kw", "final_soc", "speed_rmse_kmh",
        "energy_balance_residual", "loss_copper_kwh")


def default_cycles() -> list[str]:
    names = ["reference", "best", "worst"]
    shared = Path(__file__).resolve().parents[1].parent / "shared" / "cycles"
    names += [str(shared / f) for f in ADVISOR if (shared / f).is_file()]
    return names


def study(cycles: list[str]) -> dict:
    out = {}
    for name in cycles:
        cyc = load_cycle(name)
        runs = {"rk4 1 ms": model.SimConfig(dt=0.001, integrator="rk4")}
        runs.update({f"semi-implicit {dt * 1000:g} ms": model.SimConfig(dt=dt) for dt in STEPS_S})
        res = {}
        for label, cfg in runs.items():
            r, _ = model.run(cyc, load_params(), cfg)
            res[label] = {k: r[k] for k in KEYS}
        ref = res["rk4 1 ms"]
        for label, r in res.items():
            r["energy_vs_rk4_pct"] = 100.0 * (r["energy_per_km_kwh"] / ref["energy_per_km_kwh"] - 1.0)
            r["peak_vs_rk4_pct"] = 100.0 * (r["peak_power_kw"] / ref["peak_power_kw"] - 1.0)
            print(f"{Path(name).stem:14s} {label:22s} {r['energy_per_km_kwh']:.5f} kWh/km ({r['energy_vs_rk4_pct']:+.3f} %)  "
                  f"peak {r['peak_power_kw']:.1f} kW ({r['peak_vs_rk4_pct']:+.2f} %)  "
                  f"residual {r['energy_balance_residual']:.1e}", flush=True)
        out[Path(name).stem] = res
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", default=",".join(default_cycles()))
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args()
    res = study(args.cycles.split(","))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
