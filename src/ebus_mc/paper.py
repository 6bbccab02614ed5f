"""The reference paper's published numbers (``data/paper_reference.toml``), read in one place.

Vepsalainen et al. (2018): the energies per km of Sec. 3 and Fig. 12, the
cycle inputs of Tables 2 and 6, the validation route's auxiliary power, the
Fig. 10 fit and the real-time factors the speed comparisons cite. Every
entry in the file carries ``value``, ``unit`` and ``source``.

Standard library only, so anything (the benchmark's child processes too)
can import it::

    paper_values("energy_per_km_kwh")      # {"nominal measured": 0.7009, ...}
    paper_values("cycle_inputs.reference") # {"duration_s": 1548.0, ...}
    paper_entries("aux_power_kw")["mean"]  # {"value": 2.6, "unit": "kW", "source": "..."}
    real_time_factors()                    # [{"key", "label", "rtf", "source"}, ...]
"""

from __future__ import annotations

import copy
import functools
import tomllib
from importlib import resources
import math

__all__ = ["paper_entries", "paper_values", "real_time_factors", "fig6_inverter_map_toml"]


@functools.lru_cache(maxsize=1)
def _table() -> dict:
    text = resources.files("ebus_mc").joinpath("data/paper_reference.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def paper_entries(section: str) -> dict[str, dict]:
    """The entries of one section (dotted for nested ones, e.g. ``cycle_inputs.best``): name -> entry.

    Each entry is a fresh dict with at least ``value``, ``unit`` and ``source``.
    Raises ``KeyError`` naming the section and the ones that exist.
    """
    node = _table()
    for part in section.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(f"data/paper_reference.toml: no section '{section}' "
                           f"(sections: {', '.join(_sections(_table()))})")
        node = node[part]
    if not all(isinstance(v, dict) and "value" in v for v in node.values()):
        raise KeyError(f"data/paper_reference.toml: '{section}' holds sections, not entries")
    return copy.deepcopy(node)


def paper_values(section: str) -> dict[str, float]:
    """The values of one section: name -> value (in the entry's own unit)."""
    return {name: entry["value"] for name, entry in paper_entries(section).items()}


def real_time_factors() -> list[dict]:
    """Real-time factors to compare with: ``[{"key", "label", "rtf", "source"}]`` in file order."""
    return [{"key": key, "label": e["label"], "rtf": float(e["value"]), "source": e["source"]}
            for key, e in paper_entries("real_time_factor").items()]


def _sections(node: dict, prefix: str = "") -> list[str]:
    out = []
    for key, value in node.items():
        if isinstance(value, dict) and "value" not in value:
            name = f"{prefix}{key}"
            if all(isinstance(v, dict) and "value" in v for v in value.values()):
                out.append(name)
            else:
                out.extend(_sections(value, f"{name}."))
    return out


def fig6_inverter_map_toml() -> str:
    """The paper's Fig 6 inverter efficiency as a parameter file (``--params FILE``) that replaces the loss
    model by the table itself: ``inverter.torque_grid_nm``, ``speed_grid_rad_s`` and ``efficiency``, looked up
    bilinearly at |T| and motor speed and held at the grid's edges, as the authors' model clips its lookup.

    Cells outside the motor's torque-speed envelope (blank in the table) hold the row's last value at a lower
    speed: the envelope (2080 N m, 207 kW) never reaches them, so they only keep the grid rectangular."""
    fig6 = paper_entries("fig6_inverter")
    torque, speed = fig6["torque_nm"]["value"], fig6["speed_rad_s"]["value"]
    rows = []
    for row in fig6["efficiency"]["value"]:
        filled, last = [], None
        for e in row:
            last = e if not (isinstance(e, float) and math.isnan(e)) else last
            filled.append(last)
        rows.append(filled)
    src = "Fig 6 of Vepsalainen et al. 2018 as read from the authors' model (data/paper_reference.toml)"
    fmt = lambda xs: "[" + ", ".join(f"{x:g}" for x in xs) + "]"
    return (f"# The paper's inverter map in place of the fitted loss model (docs/model.md, \"Inverter\").\n"
            f"# Written by ebus_mc.paper.fig6_inverter_map_toml(); blank cells hold the row's last value.\n"
            f"[inverter]\n"
            f"torque_grid_nm = {{ value = {fmt(torque)}, unit = \"N m\", source = \"{src}\" }}\n"
            f"speed_grid_rad_s = {{ value = {fmt(speed)}, unit = \"rad/s\", source = \"{src}\" }}\n"
            f"efficiency = {{ value = [{', '.join(fmt(r) for r in rows)}], unit = \"-\", source = \"{src}\" }}\n")
