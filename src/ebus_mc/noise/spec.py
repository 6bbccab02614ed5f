"""Noise specs: which parameters vary, how, and why (TOML, validated on load).

A spec file (format in ``noise_specs/README.md``)::

    [meta]
    name = "paper-2018"
    description = "..."
    extends = "other-spec"          # optional: start from another spec's factors

    [factors.motor_resistance]
    kind = "tolerance"              # tolerance | extensive | mission
    target = "motor.stator_resistance_ohm"   # a parameter path, or mission.<field>
    mode = "relative"               # relative: parameter = nominal x value
                                    # absolute: parameter = value
                                    # additive: parameter = nominal + value
    distribution = "truncnormal"    # normal | truncnormal | uniform | lognormal | discrete | empirical | joint
    mean = 1.0
    sigma = 0.10
    clip_sigmas = 3.0
    unit = "-"
    why = "Table 4: +-10 % normal, read as sigma = 10 % of nominal, cut at +-3 sigma"

    [mission]                       # optional: MissionFactors fields fixed for every synthesized mission
    [schedule]                      # optional: ScheduleFactors of network sweeps' schedule missions

Everything is checked when the file is read (never inside jit): unknown
sections, fields, targets and distributions; bad distribution parameters; and
whether every value the factor can take gives a physically allowed parameter
(positivity, ranges, integers). Errors are ``SpecError`` naming the file, the
factor, the field and the value.

Modules: ``spec`` (this: ``Spec``, ``Factor``, ``load_spec``),
``distributions`` (each distribution parses its own table) and ``limits``
(the ranges every value a factor can take must respect).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from .. import params as _params
from .. import registry
from . import distributions as D
from .limits import (COUNT_FIELDS, PLAUSIBLE_RANGES, factor_violation, mission_defaults, nominal_table,
                     param_limits, to_parameter)
from ..cycles import synth
from ..cycles.synth.schedule import ScheduleFactorError, schedule_from_mapping
from .._names import did_you_mean


class SpecError(ValueError):
    """A noise spec is invalid (message names file, factor, field and value)."""


KINDS = ("tolerance", "extensive", "mission")
MODES = ("relative", "absolute", "additive")
COMMON_FIELDS = ("kind", "target", "mode", "distribution", "unit", "why")
META_FIELDS = ("name", "description", "extends", "notes")

#: Factor names may not collide with the columns the engine adds to a sample table
#: (so these are also the columns of samples.parquet that are neither factors nor outputs).
RESERVED_NAMES = frozenset({"sample", "status", "seed", "chunk"})
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


# ---------------------------------------------------------------------------
# Factor and Spec
# ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Factor:
    name: str
    kind: str
    target: str
    mode: str
    dist: D.Distribution
    unit: str
    why: str
    origin: str = ""  # the file that defined it

    @property
    def is_mission(self) -> bool:
        return self.target.startswith("mission.")

    @property
    def mission_field(self) -> str | None:
        return self.target.split(".", 1)[1] if self.is_mission else None

    def ppf(self, u) -> np.ndarray:
        return np.asarray(self.dist.ppf(u), dtype=np.float64)

    def nominal_value(self, params=None) -> float:
        """The factor's value for the nominal bus / nominal mission."""
        if self.mode == "relative":
            return 1.0
        if self.mode == "additive":
            return 0.0
        if self.is_mission:
            base = mission_defaults()[self.mission_field]
            # A field whose default is None (e.g. target_mean_speed_kmh: "not set") has no nominal
            # number: NaN, which mission_rows reads as "leave it unset".
            return math.nan if base is None else float(base)
        if params is None:
            return float(nominal_table()[self.target]["value"])
        return float(np.asarray(_params.get_path(params, self.target)))

    def to_dict(self) -> dict:
        d = {"kind": self.kind, "target": self.target, "mode": self.mode, **self.dist.to_dict(),
             "unit": self.unit, "why": self.why}
        return d


@dataclasses.dataclass(frozen=True)
class Spec:
    """A validated noise spec: an ordered set of independent factors."""

    name: str
    description: str
    factors: tuple[Factor, ...]
    path: str = ""
    files: tuple[tuple[str, str], ...] = ()  # (path, sha256) of the file and the specs it extends
    notes: str = ""
    #: fixed MissionFactors fields of every sample's synthesized mission (the spec's ``[mission]`` table):
    #: the route the mission factors vary around, instead of the synthesizer's reference route
    mission_base: tuple[tuple[str, Any], ...] = ()
    #: ``ScheduleFactors`` fields of the schedule missions of network sweeps (the spec's ``[schedule]`` table:
    #: traffic spread, signal stops, their wait, ...); empty: the defaults
    schedule_base: tuple[tuple[str, float], ...] = ()

    # -- lookup -----------------------------------------------------------
    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def d(self) -> int:
        return len(self.factors)

    def factor(self, name: str) -> Factor:
        for f in self.factors:
            if f.name == name:
                return f
        raise KeyError(f"spec '{self.name}' has no factor '{name}' (factors: {', '.join(self.factor_names)})")

    @property
    def parameter_factors(self) -> list[Factor]:
        return [f for f in self.factors if not f.is_mission]

    @property
    def mission_factors(self) -> list[Factor]:
        return [f for f in self.factors if f.is_mission]

    @property
    def has_mission(self) -> bool:
        """Each sample drives its own synthesized mission (mission factors, or a ``[mission]`` route)."""
        return bool(self.mission_base) or any(f.is_mission for f in self.factors)

    # -- transforms ---------------------------------------------------------
    def ppf(self, u) -> pd.DataFrame:
        """Unit-cube samples ``u`` (n, d) -> factor values, one column per factor, own units."""
        u = np.asarray(u, dtype=np.float64)
        if u.ndim == 1 and self.d == 1:
            u = u[:, None]
        if u.ndim != 2 or u.shape[1] != self.d:
            raise ValueError(f"spec '{self.name}' has {self.d} factors; u must have shape (n, {self.d}), "
                             f"got {u.shape}")
        if u.size and (np.nanmin(u) < 0.0 or np.nanmax(u) > 1.0 or np.isnan(u).any()):
            raise ValueError("u must lie in [0, 1] (use noise.samplers.sample_unit)")
        cols = {}
        rows: dict[str, np.ndarray] = {}  # joint group -> its rows, picked by the group's first factor
        for j, f in enumerate(self.factors):
            if isinstance(f.dist, D.JointDraw):
                if f.dist.group not in rows:
                    rows[f.dist.group] = f.dist.rows(u[:, j])
                cols[f.name] = f.dist.take(rows[f.dist.group])
            else:
                cols[f.name] = f.ppf(u[:, j])
        return pd.DataFrame(cols, columns=self.factor_names)

    def nominal_row(self, params=None) -> dict[str, float]:
        """Each factor's value for the nominal bus (1 relative, 0 additive, the nominal absolute value)."""
        return {f.name: f.nominal_value(params) for f in self.factors}

    def quantile_row(self, name: str, q: float, params=None) -> dict[str, float]:
        """Factor ``name`` at quantile ``q``, every other factor nominal."""
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"quantile q = {q!r} must lie in [0, 1]")
        row = self.nominal_row(params)
        row[name] = float(self.factor(name).ppf(np.array([q]))[0])
        return row

    def lows_highs(self, q: Sequence[float] = (0.05, 0.95)) -> dict[str, tuple[float, float]]:
        """Factor -> (value at q[0], value at q[1]), for one-at-a-time sweeps and tornado plots."""
        lo_q, hi_q = q
        return {f.name: (float(f.ppf(np.array([lo_q]))[0]), float(f.ppf(np.array([hi_q]))[0]))
                for f in self.factors}

    def moments(self) -> dict[str, tuple[float, float]]:
        """Factor -> (mean, std) of its distribution, from closed forms where they exist."""
        return {f.name: f.dist.moments() for f in self.factors}

    def to_dict(self) -> dict:
        """Everything needed to rebuild the sampling, for manifests (JSON-serialisable)."""
        return {"name": self.name, "description": self.description, "path": self.path,
                "files": [{"path": p, "sha256": h} for p, h in self.files],
                "factors": {f.name: f.to_dict() for f in self.factors},
                **({"mission": {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.mission_base}}
                   if self.mission_base else {}),
                **({"schedule": dict(self.schedule_base)} if self.schedule_base else {})}


# ---------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------

def specs_dirs() -> list[Path]:
    """Where spec names are looked up: $EBUS_MC_SPECS_DIR, the repo's noise_specs/, the package copy
    (``registry``)."""
    return registry.search_folders("spec")


def available_specs() -> list[str]:
    return list(registry.available("spec"))


def resolve_spec(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    """The spec file behind a name or path (``registry.resolve``); ``relative_to`` (the folder of a spec that
    ``extends`` this one) is tried first, as a path and as ``NAME.toml``."""
    if relative_to is not None:
        for c in (relative_to / name_or_path, relative_to / f"{name_or_path}.toml"):
            if c.is_file():
                return c
    return registry.resolve("spec", name_or_path, SpecError)


def load_spec(name_or_path: str | Path = "paper-2018") -> Spec:
    """Read and validate a noise spec by name (``noise_specs/NAME.toml``) or path."""
    return _load(resolve_spec(name_or_path), chain=())


def _load(path: Path, chain: tuple[Path, ...]) -> Spec:
    path = path.resolve()
    if path in chain:
        raise SpecError(f"{path}: [meta] extends forms a cycle: {' -> '.join(str(c) for c in chain + (path,))}")
    origin = str(path)
    try:
        raw_bytes = path.read_bytes()
        raw = tomllib.loads(raw_bytes.decode("utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{origin}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise SpecError(f"{origin}: not UTF-8 text: {e}") from None
    sha = hashlib.sha256(raw_bytes).hexdigest()

    for key in raw:
        if key not in ("meta", "factors", "mission", "schedule"):
            raise SpecError(f"{origin}: unknown section [{key}]; expected [meta], [mission], [schedule] and "
                            "[factors.NAME]")
    meta = raw.get("meta", {})
    if not isinstance(meta, Mapping):
        raise SpecError(f"{origin}: [meta] must be a table")
    for key in meta:
        if key not in META_FIELDS:
            raise SpecError(f"{origin}: [meta]: unknown field '{key}' = {meta[key]!r}"
                            f"{did_you_mean(key, META_FIELDS)}; "
                            f"expected one of {', '.join(META_FIELDS)}")
    for key in ("name", "description", "extends", "notes"):
        if key in meta and not isinstance(meta[key], str):
            raise SpecError(f"{origin}: [meta]: field '{key}' = {meta[key]!r} must be a string")

    factors: dict[str, Factor] = {}
    files: list[tuple[str, str]] = []
    mission_base: dict[str, Any] = {}
    schedule_base: dict[str, float] = {}
    if "extends" in meta:
        try:
            parent_path = resolve_spec(meta["extends"], relative_to=path.parent)
        except SpecError as e:
            raise SpecError(f"{origin}: [meta]: field 'extends' = {meta['extends']!r}: {e}") from None
        parent = _load(parent_path, chain + (path,))
        factors.update({f.name: f for f in parent.factors})
        files += list(parent.files)
        mission_base.update(dict(parent.mission_base))
        schedule_base.update(dict(parent.schedule_base))
    files.insert(0, (origin, sha))

    mission_base.update(_parse_mission_base(origin, raw.get("mission", {})))
    schedule_base.update(_parse_schedule_base(origin, raw.get("schedule", {})))
    table = raw.get("factors", {})
    if not isinstance(table, Mapping):
        raise SpecError(f"{origin}: 'factors' must be tables [factors.NAME]")
    if not table and not factors:
        raise SpecError(f"{origin}: no [factors.NAME] tables: a spec must vary at least one factor")
    for f_name, entry in table.items():
        target = entry.get("target", "") if isinstance(entry, Mapping) else ""
        if isinstance(target, str) and target.startswith("mission.") and target[8:] in mission_base:
            raise SpecError(f"{origin}: factor '{f_name}': field 'target' = {target!r} is fixed by [mission] "
                            f"({target[8:]} = {mission_base[target[8:]]!r}); vary it or fix it, not both")
    nominal = nominal_table()
    for name, entry in table.items():
        factor = _parse_factor(origin, path.parent, name, entry, nominal)
        factors[name] = factor  # a factor of the same name replaces the parent's

    groups: dict[str, Factor] = {}
    for f in factors.values():
        if isinstance(f.dist, D.JointDraw):
            first = groups.setdefault(f.dist.group, f)
            if (f.dist.sha256, f.dist.values.size) != (first.dist.sha256, first.dist.values.size):
                raise SpecError(f"{origin}: factor '{f.name}': field 'group' = {f.dist.group!r}: its file "
                                f"{f.dist.file!r} ({f.dist.values.size} rows) is not the draws table of factor "
                                f"'{first.name}' ({first.dist.file!r}, {first.dist.values.size} rows); one group "
                                "draws rows of one table")
    seen: dict[str, str] = {}
    for f in factors.values():
        if f.target in seen:
            raise SpecError(f"{origin}: factor '{f.name}': field 'target' = {f.target!r} is already varied by "
                            f"factor '{seen[f.target]}'; one factor per target")
        seen[f.target] = f.name

    return Spec(name=meta.get("name", path.stem), description=meta.get("description", ""),
                factors=tuple(factors.values()), path=origin, files=tuple(files), notes=meta.get("notes", ""),
                mission_base=tuple(mission_base.items()), schedule_base=tuple(schedule_base.items()))


def _parse_schedule_base(origin: str, table: Any) -> dict[str, float]:
    """The ``[schedule]`` table: ``ScheduleFactors`` fields of the schedule missions (network sweeps), each a
    number in its range (``cycles.synth.schedule.SCHEDULE_RANGES``)."""
    if not isinstance(table, Mapping):
        raise SpecError(f"{origin}: [schedule] must be a table of ScheduleFactors fields")
    if not table:
        return {}
    try:
        schedule_from_mapping(table)
    except ScheduleFactorError as e:
        raise SpecError(f"{origin}: [schedule]: {e}") from None
    return {k: float(v) for k, v in table.items()}


def _parse_mission_base(origin: str, table: Any) -> dict[str, Any]:
    """The ``[mission]`` table: MissionFactors fields fixed for every sample ("none" for an optional
    field left unset, a two-number list for a band), each checked with ``MissionFactors.validate``."""
    if not isinstance(table, Mapping):
        raise SpecError(f"{origin}: [mission] must be a table of MissionFactors fields")
    if not table:
        return {}
    defaults = mission_defaults()
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key not in defaults:
            raise SpecError(f"{origin}: [mission]: unknown field '{key}' = {value!r}{did_you_mean(key, defaults)}; "
                            f"expected one of {', '.join(defaults)}")
        if isinstance(value, str) and value.strip().lower() == "none":
            value = None
        elif isinstance(value, list):
            value = tuple(float(x) for x in value)
        elif isinstance(defaults[key], str):
            value = str(value)
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{origin}: [mission]: field '{key}' = {value!r} must be a number (or \"none\")")
        else:
            value = float(value)
        out[key] = value

    try:
        dataclasses.replace(synth.MissionFactors(), **out).validate()
    except (synth.MissionFactorError, TypeError) as e:
        raise SpecError(f"{origin}: [mission]: {e}") from None
    return out


def _err(origin: str, factor: str, field: str, value: Any, expected: str) -> SpecError:
    return SpecError(f"{origin}: factor '{factor}': field '{field}' = {value!r}: {expected}")


def _parse_factor(origin: str, spec_dir: Path, name: str, entry: Any, nominal: dict[str, dict]) -> Factor:
    if not _NAME_RE.match(name) or name in RESERVED_NAMES:
        raise SpecError(f"{origin}: factor '{name}': the name must be lower-case letters, digits and '_' "
                        f"(starting with a letter) and not one of {sorted(RESERVED_NAMES)}")
    if not isinstance(entry, Mapping):
        raise SpecError(f"{origin}: factor '{name}' must be a table [factors.{name}]")

    for field in ("kind", "target", "distribution", "why"):
        if field not in entry:
            raise _err(origin, name, field, None, "is required")
    for field in ("kind", "target", "mode", "distribution", "unit", "why"):
        if field in entry and not isinstance(entry[field], str):
            raise _err(origin, name, field, entry[field], "expected a string")

    kind, target, dist_name = entry["kind"], entry["target"], entry["distribution"]
    if kind not in KINDS:
        raise _err(origin, name, "kind", kind, f"expected one of {', '.join(KINDS)}")
    if dist_name not in D.DISTRIBUTIONS:
        raise _err(origin, name, "distribution", dist_name,
                   f"unknown distribution; expected one of {', '.join(D.DISTRIBUTION_FIELDS)}")
    allowed = set(COMMON_FIELDS) | set(D.DISTRIBUTION_FIELDS[dist_name])
    for field in entry:
        if field not in allowed:
            raise _err(origin, name, field, entry[field],
                       f"unknown field for a {dist_name} factor; expected one of {', '.join(sorted(allowed))}")
    why = entry["why"].strip()
    if not why:
        raise _err(origin, name, "why", entry["why"], "must justify the distribution and its numbers")

    # -- target and mode ------------------------------------------------------
    is_mission = target.startswith("mission.")
    if is_mission:
        field_name = target.split(".", 1)[1]
        defaults = mission_defaults()
        fields = tuple(defaults)
        if field_name not in fields:
            raise _err(origin, name, "target", target,
                       f"unknown mission factor{did_you_mean(target, [f'mission.{f}' for f in fields])}; expected "
                       f"mission.<field> with field one of {', '.join(fields)}")
        if kind != "mission":
            raise _err(origin, name, "kind", kind, "a mission.<field> target needs kind = \"mission\"")
        base = defaults[field_name]
        if base is not None and (isinstance(base, bool) or not isinstance(base, (int, float))):
            raise _err(origin, name, "target", target, f"is not a numeric mission factor (its default is "
                       f"{base!r}); only numbers can be sampled")
        mode = entry.get("mode", "absolute")
        if mode in ("relative", "additive"):
            if base is None or (mode == "relative" and base == 0):
                raise _err(origin, name, "mode", mode, f"the default of {target} is {base!r}, so a {mode} "
                           "factor cannot move it; use mode = \"absolute\"")
    else:
        if target not in nominal:
            hint = did_you_mean(target, nominal)
            raise _err(origin, name, "target", target,
                       f"unknown parameter{hint}; expected a section.field of data/nominal.toml or mission.<field>")
        if kind == "mission":
            raise _err(origin, name, "kind", kind, "kind = \"mission\" needs a mission.<field> target")
        if target in _params.ARRAY_FIELDS:
            raise _err(origin, name, "target", target, "is an array parameter; only scalars can be noise factors")
        if "mode" not in entry:
            raise _err(origin, name, "mode", None, f"is required; expected one of {', '.join(MODES)}")
        mode = entry["mode"]
    if mode not in MODES:
        raise _err(origin, name, "mode", mode, f"expected one of {', '.join(MODES)}")

    nominal_value = None if is_mission else float(nominal[target]["value"])
    if mode == "relative" and nominal_value == 0.0:
        raise _err(origin, name, "mode", mode, f"the nominal {target} is 0, so a relative factor cannot move it; "
                   "use mode = \"absolute\" or \"additive\"")

    # -- unit -----------------------------------------------------------------
    if mode == "relative":
        unit = entry.get("unit", "-")
        if unit != "-":
            raise _err(origin, name, "unit", unit, "a relative factor is a multiplier of the nominal: unit = \"-\"")
    elif is_mission:
        unit = entry.get("unit", "")
    else:
        punit = nominal[target]["unit"]
        unit = entry.get("unit", punit)
        if unit != punit:
            raise _err(origin, name, "unit", unit, f"{target} is in {punit!r}; an {mode} factor must use that unit")

    table = D.Table(entry, lambda field, value, expected: _err(origin, name, field, value, expected), spec_dir)
    dist = D.DISTRIBUTIONS[dist_name].from_table(table)
    factor = Factor(name=name, kind=kind, target=target, mode=mode, dist=dist, unit=unit, why=why, origin=origin)
    bad = factor_violation(factor, nominal_value)
    if bad is not None:
        raise _err(origin, name, *bad)
    return factor


__all__ = ["Spec", "Factor", "SpecError", "load_spec", "resolve_spec", "specs_dirs", "available_specs",
           "param_limits", "to_parameter", "mission_defaults", "COUNT_FIELDS", "PLAUSIBLE_RANGES", "RESERVED_NAMES",
           "KINDS", "MODES"]
