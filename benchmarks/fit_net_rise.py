"""Fit the net rise of the synthetic extremes to the paper's simulated energies (cycles.synth.extremes).

    PYTHONPATH=src python benchmarks/fit_net_rise.py [best|worst ...]

Prints, per preset, the fitted net rise (m), its energy per km and status, and the evaluations; record
the values as BEST_NET_RISE_M / WORST_NET_RISE_M in src/ebus_mc/cycles/synth/presets.py and regenerate
the built-in files with ``ebus-mc cycles synth --builtin``.
"""

import json
import sys
import time

from ebus_mc.cycles.synth.extremes import TARGETS, fit_net_rise
from ebus_mc.params import load_params
from ebus_mc.runs.engine import run_status


def main(names):
    params = load_params()
    for name in names or list(TARGETS):
        t0 = time.perf_counter()
        r = fit_net_rise(name, params=params)
        status = lambda run: run_status(run["scalars"], params)
        print(json.dumps({**{k: v for k, v in r.items() if k not in ("history", "scalars")}, "status": status(r)}))
        for h in r["history"]:
            print(f"  net rise {h['net_rise_m']:8.2f} m: {h['energy_per_km_kwh']:.4f} kWh/km ({status(h)})")
        print(f"  {len(r['history']) + 1} runs, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
