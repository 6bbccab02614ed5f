"""FASTSim 3 on our cycle with the matched bus: the child process of the benchmark's peer comparison.

Run as a script by a Python that has ``fastsim`` (``python fastsim_peer.py``),
with the payload of ``peers.fastsim_inputs`` as JSON on stdin; it writes one
line, ``MARK`` + JSON, on stdout. It imports only the standard library and
fastsim: it may run in another environment than ebus-mc (no JAX, no NumPy),
so everything it needs comes in the payload.

Two measurements, on the same vehicle and cycle:

* the one-core loop: build a ``SimDrive`` and ``walk`` it, again and again in
  this process (the median time a run, FASTSim's usual way of running many);
* every core: the same runs spread over a ``multiprocessing`` pool of one
  process per core (spawned, each builds its vehicle and cycle once before the
  clock starts); runs a second = runs / wall time of ``pool.map``.
"""

from __future__ import annotations

# Lazy imports: fastsim is an optional dependency, imported in the child that runs it

import bisect
import json
import multiprocessing
import statistics
import sys
import time
import warnings

MARK = "@@BENCH "

_VEH = None
_CYC = None


def _interp(x: list[float], xp: list[float], fp: list[float]) -> list[float]:
    """Piecewise-linear interpolation (NumPy's ``interp`` for increasing ``xp``), clamped at the ends."""
    out = []
    for v in x:
        i = bisect.bisect_right(xp, v)
        if i <= 0:
            out.append(fp[0])
        elif i >= len(xp):
            out.append(fp[-1])
        else:
            w = (v - xp[i - 1]) / (xp[i] - xp[i - 1])
            out.append(fp[i - 1] + w * (fp[i] - fp[i - 1]))
    return out


def _pool_init(veh_d: dict, cyc_d: dict) -> None:
    global _VEH, _CYC
    warnings.filterwarnings("ignore")
    import fastsim as fsim

    _VEH = fsim.Vehicle.from_dict(veh_d)
    _CYC = fsim.Cycle.from_dict(cyc_d)


def _pool_run(_i: int) -> float:
    import fastsim as fsim

    sd = fsim.SimDrive(_VEH, _CYC)
    sd.walk()
    return 1.0


def _vehicle_dict(fsim, pay: dict) -> dict:
    veh_d = fsim.Vehicle.from_resource("2022_Renault_Zoe_ZE50_R135.yaml").to_dict()
    bev = veh_d["pt_type"]["BEV"]
    # a flat efficiency curve: constant motor+inverter efficiency (the input-side grid is output / eta)
    eta = pay["motor_efficiency"]
    em = bev["em"]
    grid = list(em["eff_interp_achieved"]["data"]["grid"][0]["data"])
    em["eff_interp_achieved"]["data"]["values"]["data"] = [eta] * len(grid)
    em["eff_interp_at_max_input"]["data"]["grid"][0]["data"] = [x / eta for x in grid]
    em["eff_interp_at_max_input"]["data"]["values"]["data"] = [eta] * len(grid)
    # FASTSim 3.1 stops with "edrv charge power exceeds max charge power" when braking asks more than the
    # motor's rating instead of sending the rest to the friction brakes, so the rating is raised until it
    # never binds (the reference cycle stays inside the bus's limits in our model too)
    em["pwr_out_max_watts"] = max(pay["motor_power_w"], pay.get("fastsim_motor_power_w", 1.0e6))
    bev["res"]["eff_interp"] = {"Constant": pay["battery_efficiency"]}
    bev["res"]["energy_capacity_joules"] = pay["battery_energy_j"]
    bev["res"]["state"]["soc"] = pay["initial_soc"]
    bev["transmission"]["eff_interp"] = pay["gear_efficiency"]
    ch = veh_d["chassis"]
    ch["frontal_area_square_meters"] = pay["frontal_area_m2"]
    ch["wheel_rr_coef"] = pay["rolling_resistance"]
    ch["wheel_radius_meters"] = pay["tyre_radius_m"]
    ch["num_wheels"] = 4
    ch["wheel_inertia_kilogram_square_meters"] = pay["inertia_mass_kg"] * pay["tyre_radius_m"] ** 2 / 4
    ch["glider_mass_kilograms"] = None
    ch["cargo_mass_kilograms"] = None
    ch["drag_coef"] = pay["drag_coefficient"]
    veh_d["mass_kilograms"] = pay["mass_kg"]
    veh_d["pwr_aux_base_watts"] = pay["aux_power_w"]
    veh_d["name"] = "ebus-mc reference bus (matched)"
    return veh_d


def _cycle_dict(pay: dict, dt_s: float | None) -> dict:
    t, v, g = list(pay["time_s"]), list(pay["speed_mps"]), list(pay["grade"])
    if dt_s is not None:
        tt = [i * dt_s for i in range(int(t[-1] / dt_s + 1e-9) + 1)]
        v, g, t = _interp(tt, t, v), _interp(tt, t, g), tt
    return {"time_seconds": t, "speed_meters_per_second": v, "grade": g,
            "temp_amb_air_kelvin": [pay["ambient_k"]] * len(t)}


def _once(fsim, cyc, veh):
    t0 = time.perf_counter()
    sd = fsim.SimDrive(veh, cyc)
    t1 = time.perf_counter()
    sd.walk()
    t2 = time.perf_counter()
    return sd, t1 - t0, t2 - t1


def _pool_throughput(veh_d: dict, cyc_d: dict, processes: int, runs: int) -> dict:
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(processes, initializer=_pool_init, initargs=(veh_d, cyc_d)) as pool:
        pool.map(_pool_run, range(processes), chunksize=1)  # every process started and warm
        t0 = time.perf_counter()
        done = sum(pool.map(_pool_run, range(runs), chunksize=max(runs // (4 * processes), 1)))
        wall = time.perf_counter() - t0
    return {"processes": processes, "runs": int(done), "wall_s": wall, "runs_per_s": done / wall}


def main() -> None:
    warnings.filterwarnings("ignore")
    import fastsim as fsim

    pay = json.loads(sys.stdin.read())
    veh_d = _vehicle_dict(fsim, pay)
    ch = veh_d["chassis"]
    out = {"fastsim": getattr(fsim, "__version__", "?"), "python": sys.version.split()[0], "runs": []}
    min_s = float(pay.get("min_loop_s", 3.0))
    for label, dt_s in (("1 s steps (FASTSim's usual)", 1.0), ("cycle's own samples", None)):
        cyc_d = _cycle_dict(pay, dt_s)
        cyc = fsim.Cycle.from_dict(cyc_d)
        # FASTSim uses its own air density: scale Cd so the drag force matches ours
        ch["drag_coef"] = pay["drag_coefficient"]
        sd, _, _ = _once(fsim, cyc, fsim.Vehicle.from_dict(veh_d))
        rho_fs = float(sd.to_dict()["veh"]["state"]["air_density_kilograms_per_cubic_meter"])
        ch["drag_coef"] = pay["drag_coefficient"] * pay["air_density"] / rho_fs
        veh = fsim.Vehicle.from_dict(veh_d)
        times = []
        t_start = time.perf_counter()
        while len(times) < int(pay.get("repeats", 20)) or time.perf_counter() - t_start < min_s:
            sd, t_build, t_walk = _once(fsim, cyc, veh)
            times.append((t_build, t_walk))
        d = sd.to_dict()
        vs = d["veh"]["state"]
        res = d["veh"]["pt_type"]["BEV"]["res"]["state"]
        dist_km = vs["dist_meters"] / 1000.0
        e_kwh = res["energy_out_electrical_joules"] / 3.6e6
        walk = statistics.median(w for _, w in times)
        total = statistics.median(b + w for b, w in times)
        run = {"label": label, "steps": int(cyc.len()), "walk_s": walk, "build_and_walk_s": total,
               "repeats": len(times), "runs_per_s_one_core": 1.0 / total,
               "rtf": float(pay["time_s"][-1]) / total, "energy_per_km_kwh": e_kwh / max(dist_km, 1e-9),
               "distance_km": dist_km, "battery_energy_kwh": e_kwh, "aux_energy_kwh": res["energy_aux_joules"] / 3.6e6,
               "trace_met": bool(vs.get("cyc_met_overall", True)), "fastsim_air_density": rho_fs,
               "drag_coef_used": ch["drag_coef"], "final_soc": res["soc"]}
        processes = int(pay.get("pool_processes") or 0)
        if processes and dt_s == 1.0:
            runs = max(4 * processes, int(float(pay.get("pool_seconds", 5.0)) / total * processes))
            run["pool"] = _pool_throughput(veh_d, cyc_d, processes, runs)
        out["runs"].append(run)
    sys.stdout.write(MARK + json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
