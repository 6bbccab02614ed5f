"""A measured mission's stretches on and off the overhead line, and what they ask of a battery.

A battery trolleybus runs on the line where the wires are and on its battery between them; in-motion
charging on the wire must restore what the off-wire stretches used. From a mission with a grid channel
(``grid_available``, 0/1) and its measured electric demand (``measured_power_w``, traction plus
auxiliaries net of recuperation: consumer-side, the same on and off the wire) this gives

* ``wire_stretches``: each run of samples on or off the wire, with its duration, distance and measured
  net demand (kWh, trapezoid rule over the samples);
* ``charging_requirement``: the largest net demand of one off-wire stretch (what the battery's window
  must hold) and the least charging power at the battery terminals that puts the off-wire demand back
  on the wire, sum(E_off) / sum(T_on): below it the battery drains over a long mission, whatever its size.

The ztbus-19m vehicle file derives its in-motion charging values from these figures on the shared
mission (docs/ztbus.md, "In-motion charging"; a test recomputes them). Only the off-wire demand enters,
never the mission's energy per km.
"""

from __future__ import annotations

import numpy as np

from .core import Cycle, CycleError

#: Margin of the ztbus-19m charging power over ``charging_requirement``'s least power (assumption: the model's
#: demand off the wire is not the measured one, and charging tapers below its target SOC).
CHARGE_POWER_MARGIN = 2.0


def wire_stretches(cycle: Cycle) -> list[dict]:
    """The mission's runs of samples on (``on_wire`` True) and off the wire, in time order: start and
    duration (s), distance (km) and the measured net electric demand (kWh) of each."""
    ch = cycle.channels or {}
    for key in ("grid_available", "measured_power_w"):
        if key not in ch:
            raise CycleError(f"mission {cycle.name!r} has no {key} channel; on- and off-wire stretches need "
                             f"grid_available and measured_power_w")
    t = np.asarray(cycle.time_s, float)
    on = np.asarray(ch["grid_available"], float) > 0.5
    power = np.asarray(ch["measured_power_w"], float)
    v = np.asarray(cycle.speed_mps, float)
    # a stretch runs from its first sample to the next stretch's first sample (the interval in between
    # belongs to the stretch whose state held at its start, as the model holds the grid channel)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(on.astype(int))) + 1])
    ends = np.concatenate([starts[1:], [t.size - 1]])
    out = []
    for a, b in zip(starts, ends):
        if b <= a:
            continue
        seg = slice(a, b + 1)
        dt = np.diff(t[seg])
        out.append({"on_wire": bool(on[a]), "start_s": float(t[a]), "duration_s": float(t[b] - t[a]),
                    "distance_km": float(np.sum(0.5 * (v[seg][1:] + v[seg][:-1]) * dt)) / 1000.0,
                    "demand_kwh": float(np.sum(0.5 * (power[seg][1:] + power[seg][:-1]) * dt)) / 3.6e6})
    return out


def charging_requirement(cycle: Cycle) -> dict:
    """What the mission's off-wire stretches ask of the battery and of in-motion charging.

    ``max_off_wire_kwh``: the largest measured net demand of one off-wire stretch (the battery's window must
    hold at least that); ``charge_power_w``: the least charging power at the terminals that puts the whole
    off-wire demand back in the time on the wire, sum(E_off) / sum(T_on) (a long mission repeating this one
    drains the battery below it, whatever its size); ``off_wire_kwh`` and ``on_wire_s``, the two sums;
    ``on_wire_share``: the share of time on the wire."""
    parts = wire_stretches(cycle)
    off = [s for s in parts if not s["on_wire"]]
    on_s = sum(s["duration_s"] for s in parts if s["on_wire"])
    if not off:
        raise CycleError(f"mission {cycle.name!r} never leaves the wire: nothing for a battery to hold")
    if on_s <= 0:
        raise CycleError(f"mission {cycle.name!r} is never on the wire: nothing can charge in motion")
    off_kwh = sum(s["demand_kwh"] for s in off)
    total = sum(s["duration_s"] for s in parts)
    return {"max_off_wire_kwh": max(s["demand_kwh"] for s in off), "charge_power_w": off_kwh * 3.6e6 / on_s,
            "off_wire_kwh": off_kwh, "on_wire_s": on_s, "off_wire_stretches": len(off),
            "on_wire_share": on_s / max(total, 1e-9)}


__all__ = ["wire_stretches", "charging_requirement", "CHARGE_POWER_MARGIN"]
