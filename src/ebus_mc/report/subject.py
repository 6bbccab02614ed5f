"""What a sweep simulated, read from its manifest: which bus, what it drove, and where its powers are measured.

Every title, axis label and note of a report that names the bus, the cycle or
missions, or a power or voltage takes its words from one ``Subject``:

- the bus: the built-in vehicle whose parameters the manifest's equal (or the
  closest one, with the fields that differ); only a report of the paper's bus
  (``paper-2018``) draws the paper's figures and numbers beside its own;
- what the samples drove: the sweep's cycle, or, when the spec synthesizes a
  mission per sample (a ``[mission]`` route or mission factors), those missions
  (the cycle the sweep was given is then not driven);
- where the traced power and voltage are measured: the model's
  ``battery_power_kw`` / ``battery_voltage_v`` are taken at the DC link, which
  is the battery's terminals on a battery bus, and fed by the overhead line while
  a trolleybus is on the wire (docs/model.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from ..params import DEFAULT_VEHICLE, identify_vehicle, vehicle_meta

#: The bus of the reference paper: its report draws the paper's figures beside ebus-mc's.
PAPER_VEHICLE = DEFAULT_VEHICLE


@dataclasses.dataclass(frozen=True)
class Subject:
    vehicle: str                  # built-in vehicle name, or "custom parameters"
    vehicle_description: str      # the vehicle file's [meta] description ("" when unknown)
    differs: tuple[str, ...]      # parameter fields that differ from that vehicle's file
    line_supply: bool             # the bus has an overhead-line supply (supply.grid_voltage_v > 0)
    missions: bool                # every sample drove its own synthesized mission
    spec: str                     # the noise spec's name
    cycle: str                    # the sweep's cycle name (not driven when ``missions``)
    cycle_synthesized: bool | None

    @property
    def paper_bus(self) -> bool:
        """The reference paper's bus (its parameters, perhaps with a few fields changed)."""
        return self.vehicle == PAPER_VEHICLE

    @property
    def bus(self) -> str:
        """The bus in a few words, for titles: ``ztbus-19m`` or ``paper-2018 (2 fields changed)``."""
        if self.differs and self.vehicle != "custom parameters":
            n = len(self.differs)
            return f"{self.vehicle} ({n} field{'s' if n > 1 else ''} changed)"
        return self.vehicle

    @property
    def drive(self) -> str:
        """What the samples drove, for titles: ``cycle reference`` or ``missions of spec ztbus-zurich``."""
        return f"missions of spec {self.spec}" if self.missions else f"cycle {self.cycle}"

    @property
    def drive_long(self) -> str:
        """What the samples drove, in a sentence for the page and the CLI."""
        if self.missions:
            return (f"every sample drove its own mission, synthesized from spec {self.spec}'s route and mission "
                    f"factors (the sweep's cycle '{self.cycle}' was not driven)")
        kind = {True: "SYNTHESIZED", False: "from a file", None: "origin not recorded"}[self.cycle_synthesized]
        return f"every sample drove cycle {self.cycle} ({kind})"

    @property
    def where(self) -> str:
        """Where the traced power and voltage are measured."""
        return "DC link" if self.line_supply else "battery"

    @property
    def power_name(self) -> str:
        """The traced power in words (titles, captions)."""
        return "DC-link power" if self.line_supply else "battery power"

    @property
    def power_label(self) -> str:
        """Axis label of the traced ``battery_power_kw``."""
        return f"{self.power_name} (kW)"

    @property
    def voltage_label(self) -> str:
        """Axis label of the traced ``battery_voltage_v``."""
        return "DC-link voltage (V)" if self.line_supply else "battery terminal voltage (V)"

    @property
    def power_note(self) -> str:
        """One sentence on where power and voltage are measured (captions)."""
        if self.line_supply:
            return ("Power and voltage are at the DC link: fed by the overhead line while the bus is on the wire "
                    "(the battery then carries no current), by the battery off it; the DC-link voltage on the wire "
                    "is the line's voltage under load.")
        return "Power and voltage are at the battery terminals (a battery bus: the DC link is the battery)."

    @property
    def energy_label(self) -> str:
        """Axis label of ``energy_per_km_kwh`` (energy at the DC link per km)."""
        return f"energy consumption at the {self.where} (kWh/km)"


def _is_mission_spec(spec: Any) -> bool:
    if not isinstance(spec, Mapping):
        return False
    if spec.get("mission"):
        return True
    factors = spec.get("factors")
    if isinstance(factors, Mapping):
        return any(isinstance(f, Mapping) and f.get("kind") == "mission" for f in factors.values())
    return False


def subject_of(manifest: Mapping[str, Any]) -> Subject:
    """The ``Subject`` of a sweep (or block sweep) manifest."""
    params = manifest.get("params") if isinstance(manifest.get("params"), Mapping) else {}
    recorded = manifest.get("vehicle")
    if isinstance(recorded, str) and recorded:
        vehicle, differs = recorded, ()
    elif params:
        vehicle, differs = identify_vehicle(params)
    else:  # an old manifest without parameters ran the default bus
        vehicle, differs = PAPER_VEHICLE, ()
    description = ""
    if vehicle != "custom parameters":
        try:
            description = str(vehicle_meta(vehicle).get("description", ""))
        except Exception:  # noqa: BLE001 - a vehicle file not on this machine: the name alone
            description = ""
    line_supply = float(params.get("supply.grid_voltage_v", 0.0) or 0.0) > 0.0
    spec = manifest.get("spec", "?")
    spec_name = str(spec.get("name", spec.get("path", "(inline spec)"))) if isinstance(spec, Mapping) else str(spec)
    cycle = manifest.get("cycle") if isinstance(manifest.get("cycle"), Mapping) else {}
    syn = cycle.get("synthesized")
    return Subject(vehicle=vehicle, vehicle_description=description, differs=tuple(differs),
                   line_supply=line_supply, missions=_is_mission_spec(spec), spec=spec_name,
                   cycle=str(cycle.get("name", "?")), cycle_synthesized=None if syn is None else bool(syn))
