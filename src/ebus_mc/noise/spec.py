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
    distribution = "truncnormal"    # normal | truncnormal | uniform | lognormal | discrete | empirical
    mean = 1.0
    sigma = 0.10
    clip_sigmas = 3.0
    unit = "-"
    why = "Table 4: +-10 % normal, read as sigma = 10 % of nominal, cut at +-3 sigma"

Everything is checked when the file is read (never inside jit): unknown
sections, fields, targets and distributions; bad distribution parameters; and
whether every value the factor can take gives a physically allowed parameter
(positivity, ranges, integers). Errors are ``SpecError`` naming the file, the
factor, the field and the value.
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
from . import distributions as D


class SpecError(ValueError):
    """A noise spec is invalid (message names file, factor, field and value)."""


KINDS = ("tolerance", "extensive", "mission")
MODES = ("relative", "absolute", "additive")
COMMON_FIELDS = ("kind", "target", "mode", "distribution", "unit", "why")
META_FIELDS = ("name", "description", "extends", "notes")

#: Factor names may not collide with the columns the engine adds to a sample table.
RESERVED_NAMES = {"sample", "status", "seed", "chunk"}
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")

#: Parameters that take integer values only (counts).
INTEGER_FIELDS = {"battery.cells_series", "battery.cells_parallel", "motor.pole_pairs"}

#: Physically plausible ranges, tighter than (or in addition to) ``params.RANGES``:
#: path -> (low, high, low_open, high_open).
PLAUSIBLE_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "battery.initial_soc": (0.0, 1.0, True, False),               # (0, 1]: an empty pack cannot start a trip
    "environment.ambient_temperature_c": (-50.0, 50.0, False, False),  # beyond any bus service climate
    "battery.temperature_c": (-40.0, 70.0, False, False),         # LFP storage/operation limits
    "environment.headwind_mps": (-30.0, 30.0, False, False),      # storm force; buses stop running
    "vehicle.mass_kg": (1000.0, 40000.0, False, False),           # a 12 m bus is 11-19 t; generous
    "battery.age_cycles": (0.0, 1e6, False, False),               # and < 5 N_nom, checked separately (f1 > 0)
}

#: Mission factors' allowed ranges where the synthesizer does not say more:
#: field -> (low, high, low_open, high_open).
MISSION_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "route_length_km": (0.0, math.inf, True, True),
    "stops_per_km": (0.0, 20.0, False, False),
    "dwell_mean_s": (0.0, 600.0, False, False),
    "traffic_level": (0.0, 1.0, False, False),
    "accel_mps2": (0.0, 3.0, True, False),
    "decel_mps2": (0.0, 5.0, True, False),
    "max_grade": (-0.3, 0.3, False, False),
}

#: MissionFactors fields named by docs/INTERFACES.md, used only while
#: ``ebus_mc.cycles.synth`` cannot be imported.
DOCUMENTED_MISSION_FIELDS = ("route_length_km", "stops_per_km", "dwell_mean_s", "traffic_level",
                             "accel_mps2", "decel_mps2", "max_grade")


# ---------------------------------------------------------------------------
# Parameter and mission metadata
# ---------------------------------------------------------------------------

def _nominal_table() -> dict[str, dict]:
    return {row["name"]: row for row in _params.parameter_table()}


def param_limits(path: str) -> tuple[float, float, bool, bool]:
    """(low, high, low_open, high_open) a parameter's values must lie in."""
    lo, hi, lo_open, hi_open = -math.inf, math.inf, True, True
    if path in _params.RANGES:
        lo, hi = _params.RANGES[path]
        lo_open = hi_open = False
    if path in _params.POSITIVE_FIELDS and lo <= 0:
        lo, lo_open = 0.0, True
    if path in PLAUSIBLE_RANGES:
        plo, phi, plo_open, phi_open = PLAUSIBLE_RANGES[path]
        if plo > lo or (plo == lo and plo_open):
            lo, lo_open = plo, plo_open
        if phi < hi or (phi == hi and phi_open):
            hi, hi_open = phi, phi_open
    return lo, hi, lo_open, hi_open


def _interval_text(lim: tuple[float, float, bool, bool]) -> str:
    lo, hi, lo_open, hi_open = lim
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def inside(x, lim: tuple[float, float, bool, bool]) -> np.ndarray:
    """Elementwise: x lies in the interval ``lim`` (NaN never does)."""
    x = np.asarray(x, dtype=np.float64)
    lo, hi, lo_open, hi_open = lim
    ok_lo = x > lo if lo_open else x >= lo
    ok_hi = x < hi if hi_open else x <= hi
    return ok_lo & ok_hi


def _inside(x: float, lim: tuple[float, float, bool, bool]) -> bool:
    return bool(inside(x, lim))


def mission_defaults() -> dict[str, Any] | None:
    """Field -> default value of ``cycles.synth.MissionFactors``; None if the module is missing."""
    try:
        from ..cycles import synth
    except ImportError:
        return None
    out = {}
    for f in dataclasses.fields(synth.MissionFactors):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            out[f.name] = f.default_factory()  # type: ignore[misc]
        else:
            out[f.name] = None
    return out


def _mission_fields() -> tuple[str, ...]:
    d = mission_defaults()
    return tuple(d) if d is not None else DOCUMENTED_MISSION_FIELDS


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
            defaults = mission_defaults()
            if defaults is None:
                raise SpecError(f"{self.origin}: factor '{self.name}': the nominal value of '{self.target}' "
                                "needs ebus_mc.cycles.synth.MissionFactors, which cannot be imported")
            base = defaults[self.mission_field]
            # A field whose default is None (e.g. target_mean_speed_kmh: "not set") has no nominal
            # number: NaN, which mission_rows reads as "leave it unset".
            return math.nan if base is None else float(base)
        if params is None:
            return float(_nominal_table()[self.target]["value"])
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
        return any(f.is_mission for f in self.factors)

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
        cols = {f.name: f.ppf(u[:, j]) for j, f in enumerate(self.factors)}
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
                "factors": {f.name: f.to_dict() for f in self.factors}}


# ---------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------

def specs_dirs() -> list[Path]:
    """Where spec names are looked up: $EBUS_MC_SPECS_DIR, the repo's noise_specs/, the package copy."""
    dirs = []
    env = os.environ.get("EBUS_MC_SPECS_DIR")
    if env:
        dirs += [Path(p) for p in env.split(os.pathsep) if p]
    here = Path(__file__).resolve()
    dirs.append(here.parents[3] / "noise_specs")       # src/ebus_mc/noise/spec.py -> repo/noise_specs
    dirs.append(here.parents[1] / "data" / "noise_specs")  # package copy (installed wheels)
    return dirs


def available_specs() -> list[str]:
    names = set()
    for d in specs_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def resolve_spec(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    p = Path(name_or_path)
    candidates = []
    if relative_to is not None:
        candidates += [relative_to / p, relative_to / f"{p}.toml"]
    looks_like_path = isinstance(name_or_path, Path) or p.suffix == ".toml" or os.sep in str(name_or_path)
    if looks_like_path:
        candidates.append(p)
    else:
        candidates += [d / f"{p}.toml" for d in specs_dirs()]
        candidates.append(p)
    for c in candidates:
        if c.is_file():
            return c
    raise SpecError(f"{name_or_path}: noise spec not found (looked in "
                    f"{', '.join(str(d) for d in specs_dirs())}; available: {', '.join(available_specs()) or 'none'})")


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
        if key not in ("meta", "factors"):
            raise SpecError(f"{origin}: unknown section [{key}]; expected [meta] and [factors.NAME]")
    meta = raw.get("meta", {})
    if not isinstance(meta, Mapping):
        raise SpecError(f"{origin}: [meta] must be a table")
    for key in meta:
        if key not in META_FIELDS:
            raise SpecError(f"{origin}: [meta]: unknown field '{key}' = {meta[key]!r}; "
                            f"expected one of {', '.join(META_FIELDS)}")
    for key in ("name", "description", "extends", "notes"):
        if key in meta and not isinstance(meta[key], str):
            raise SpecError(f"{origin}: [meta]: field '{key}' = {meta[key]!r} must be a string")

    factors: dict[str, Factor] = {}
    files: list[tuple[str, str]] = []
    if "extends" in meta:
        try:
            parent_path = resolve_spec(meta["extends"], relative_to=path.parent)
        except SpecError as e:
            raise SpecError(f"{origin}: [meta]: field 'extends' = {meta['extends']!r}: {e}") from None
        parent = _load(parent_path, chain + (path,))
        factors.update({f.name: f for f in parent.factors})
        files += list(parent.files)
    files.insert(0, (origin, sha))

    table = raw.get("factors", {})
    if not isinstance(table, Mapping):
        raise SpecError(f"{origin}: 'factors' must be tables [factors.NAME]")
    if not table and not factors:
        raise SpecError(f"{origin}: no [factors.NAME] tables: a spec must vary at least one factor")
    nominal = _nominal_table()
    for name, entry in table.items():
        factor = _parse_factor(origin, path.parent, name, entry, nominal)
        factors[name] = factor  # a factor of the same name replaces the parent's

    seen: dict[str, str] = {}
    for f in factors.values():
        if f.target in seen:
            raise SpecError(f"{origin}: factor '{f.name}': field 'target' = {f.target!r} is already varied by "
                            f"factor '{seen[f.target]}'; one factor per target")
        seen[f.target] = f.name

    return Spec(name=meta.get("name", path.stem), description=meta.get("description", ""),
                factors=tuple(factors.values()), path=origin, files=tuple(files), notes=meta.get("notes", ""))


def _err(origin: str, factor: str, field: str, value: Any, expected: str) -> SpecError:
    return SpecError(f"{origin}: factor '{factor}': field '{field}' = {value!r}: {expected}")


def _number(origin, name, entry, field, *, default=None, required=True) -> float:
    if field not in entry:
        if required:
            raise _err(origin, name, field, None, "is required")
        return default
    v = entry[field]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(origin, name, field, v, "expected a number")
    v = float(v)
    if np.isnan(v):
        raise _err(origin, name, field, v, "expected a number, not NaN")
    return v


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
    if dist_name not in D.DISTRIBUTION_FIELDS:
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
        fields = _mission_fields()
        if field_name not in fields:
            raise _err(origin, name, "target", target,
                       f"unknown mission factor; expected mission.<field> with field one of {', '.join(fields)}")
        if kind != "mission":
            raise _err(origin, name, "kind", kind, "a mission.<field> target needs kind = \"mission\"")
        defaults = mission_defaults()
        if defaults is not None:
            base = defaults[field_name]
            if base is not None and (isinstance(base, bool) or not isinstance(base, (int, float))):
                raise _err(origin, name, "target", target, f"is not a numeric mission factor (its default is "
                           f"{base!r}); only numbers can be sampled")
        mode = entry.get("mode", "absolute")
        if mode in ("relative", "additive"):
            base = None if defaults is None else defaults[field_name]
            if defaults is not None and (base is None or (mode == "relative" and base == 0)):
                raise _err(origin, name, "mode", mode, f"the default of {target} is {base!r}, so a {mode} "
                           "factor cannot move it; use mode = \"absolute\"")
    else:
        if target not in nominal:
            close = [p for p in nominal if p.split(".")[-1] == target.split(".")[-1]]
            hint = f" (did you mean {close[0]}?)" if close else ""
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

    dist = _parse_distribution(origin, spec_dir, name, dist_name, entry)
    factor = Factor(name=name, kind=kind, target=target, mode=mode, dist=dist, unit=unit, why=why, origin=origin)
    _check_physics(origin, factor, nominal_value)
    return factor


def _parse_distribution(origin: str, spec_dir: Path, name: str, dist_name: str, e: Mapping) -> D.Distribution:
    num = lambda field, **kw: _number(origin, name, e, field, **kw)  # noqa: E731

    def check_sigma(field):
        s = num(field)
        if s < 0 or not np.isfinite(s):
            raise _err(origin, name, field, e[field], "must be finite and >= 0")
        return s

    def check_order(lo, hi, strict):
        if lo > hi or (strict and lo == hi):
            raise _err(origin, name, "lower", e.get("lower"),
                       f"must be {'<' if strict else '<='} upper = {e.get('upper')!r}")

    if dist_name == "normal":
        mean, sigma = num("mean"), check_sigma("sigma")
        if not np.isfinite(mean):
            raise _err(origin, name, "mean", e["mean"], "must be finite")
        return D.Normal(mean, sigma)

    if dist_name == "truncnormal":
        mean, sigma = num("mean"), check_sigma("sigma")
        if not np.isfinite(mean):
            raise _err(origin, name, "mean", e["mean"], "must be finite")
        lower = num("lower", default=-math.inf, required=False)
        upper = num("upper", default=math.inf, required=False)
        k = num("clip_sigmas", default=None, required=False)
        if k is not None:
            if not k > 0:
                raise _err(origin, name, "clip_sigmas", e["clip_sigmas"], "must be > 0")
            lower, upper = max(lower, mean - k * sigma), min(upper, mean + k * sigma)
        if not (np.isfinite(lower) or np.isfinite(upper)):
            raise _err(origin, name, "distribution", "truncnormal",
                       "needs lower, upper or clip_sigmas (untruncated: use distribution = \"normal\")")
        if "lower" in e and "upper" in e:
            check_order(e["lower"], e["upper"], strict=True)
        if lower >= upper:
            raise _err(origin, name, "clip_sigmas" if k is not None else "lower", e.get("clip_sigmas", e.get("lower")),
                       f"leaves an empty interval [{lower:g}, {upper:g}]")
        if sigma == 0:
            if not lower <= mean <= upper:
                raise _err(origin, name, "mean", mean, f"sigma = 0 with mean outside [{lower:g}, {upper:g}]")
        else:
            from scipy.special import ndtr
            mass = ndtr((upper - mean) / sigma) - ndtr((lower - mean) / sigma)
            if mass < 1e-9:
                raise _err(origin, name, "lower", e.get("lower"),
                           f"[{lower:g}, {upper:g}] holds {mass:.1e} of the parent normal N({mean:g}, {sigma:g}); "
                           "the truncation must keep a sizeable part of it")
        return D.TruncNormal(mean, sigma, lower, upper, k)

    if dist_name == "uniform":
        lower, upper = num("lower"), num("upper")
        if not (np.isfinite(lower) and np.isfinite(upper)):
            raise _err(origin, name, "lower" if not np.isfinite(lower) else "upper",
                       e["lower"] if not np.isfinite(lower) else e["upper"], "must be finite")
        check_order(lower, upper, strict=False)
        return D.Uniform(lower, upper)

    if dist_name == "lognormal":
        median, s = num("median"), check_sigma("sigma_log")
        if not (median > 0 and np.isfinite(median)):
            raise _err(origin, name, "median", e["median"], "must be finite and > 0")
        lower = num("lower", default=0.0, required=False)
        upper = num("upper", default=math.inf, required=False)
        if lower < 0:
            raise _err(origin, name, "lower", e["lower"], "a lognormal is positive: lower must be >= 0")
        check_order(lower, upper, strict=True)
        dist = D.LogNormal(median, s, lower, upper)
        if s > 0:
            za, zb = dist._z_bounds()
            from scipy.special import ndtr
            if ndtr(zb) - ndtr(za) < 1e-9:
                raise _err(origin, name, "lower", e.get("lower"),
                           f"[{lower:g}, {upper:g}] holds almost none of the lognormal (median {median:g})")
        elif not lower <= median <= upper:
            raise _err(origin, name, "median", median, f"sigma_log = 0 with the median outside [{lower:g}, {upper:g}]")
        return dist

    if dist_name == "discrete":
        values, weights = e["values"] if "values" in e else None, e["weights"] if "weights" in e else None
        for field, seq in (("values", values), ("weights", weights)):
            if not isinstance(seq, list) or not seq or any(isinstance(x, bool) or not isinstance(x, (int, float))
                                                           for x in seq):
                raise _err(origin, name, field, seq, "expected a non-empty list of numbers")
        if len(values) != len(weights):
            raise _err(origin, name, "weights", weights, f"needs one weight per value ({len(values)} values)")
        v, w = np.asarray(values, dtype=np.float64), np.asarray(weights, dtype=np.float64)
        if not np.all(np.isfinite(v)):
            raise _err(origin, name, "values", values, "must be finite")
        if np.unique(v).size != v.size:
            raise _err(origin, name, "values", values, "must be distinct")
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise _err(origin, name, "weights", weights, "must be finite and >= 0")
        if abs(w.sum() - 1.0) > 1e-6:
            raise _err(origin, name, "weights", weights, f"must sum to 1 (they sum to {w.sum():.6g})")
        order = np.argsort(v)
        return D.Discrete(tuple(float(x) for x in v[order]), tuple(float(x) for x in w[order] / w.sum()))

    if dist_name == "empirical":
        file, column = e["file"] if "file" in e else None, e["column"] if "column" in e else None
        if not isinstance(file, str) or not file:
            raise _err(origin, name, "file", file, "expected a CSV path relative to the spec file")
        if not isinstance(column, str) or not column:
            raise _err(origin, name, "column", column, "expected a column name")
        method = e.get("method", "linear")
        if method not in D.EMPIRICAL_METHODS:
            raise _err(origin, name, "method", method, f"expected one of {', '.join(D.EMPIRICAL_METHODS)}")
        csv = Path(file) if Path(file).is_absolute() else spec_dir / file
        if not csv.is_file():
            raise _err(origin, name, "file", file, f"file not found ({csv})")
        try:
            frame = pd.read_csv(csv)
        except Exception as ex:  # noqa: BLE001 - any parse failure is reported with the file named
            raise _err(origin, name, "file", file, f"cannot be read as CSV: {ex}") from None
        if column not in frame.columns:
            raise _err(origin, name, "column", column, f"not in {csv.name} (columns: {', '.join(map(str, frame.columns))})")
        col = pd.to_numeric(frame[column], errors="coerce")
        bad = col.isna() & frame[column].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise _err(origin, name, "column", column,
                       f"{csv.name} row {row + 2} holds {frame[column].iloc[row]!r}, not a number")
        data = col.dropna().to_numpy(dtype=np.float64)
        if data.size < 2 or not np.all(np.isfinite(data)):
            raise _err(origin, name, "column", column, f"needs >= 2 finite values in {csv.name} (got {data.size})")
        sha = hashlib.sha256(csv.read_bytes()).hexdigest()
        return D.Empirical(file=file, column=column, data=np.sort(data), method=method, sha256=sha)

    raise AssertionError(dist_name)  # unreachable: names checked above


def _support_fields(dist: D.Distribution) -> tuple[str, str]:
    """The spec fields that set the low and the high end of a distribution's support."""
    if isinstance(dist, D.Normal):
        return "distribution", "distribution"
    if isinstance(dist, D.TruncNormal):
        lo = "clip_sigmas" if dist.clip_sigmas is not None and dist.lower == dist.mean - dist.clip_sigmas * dist.sigma \
            else "lower"
        hi = "clip_sigmas" if dist.clip_sigmas is not None and dist.upper == dist.mean + dist.clip_sigmas * dist.sigma \
            else "upper"
        return lo, hi
    if isinstance(dist, D.LogNormal):
        return "lower", "upper"
    if isinstance(dist, D.Discrete):
        return "values", "values"
    if isinstance(dist, D.Empirical):
        return "column", "column"
    return "lower", "upper"


def to_parameter(mode: str, nominal_value: float, value):
    """The parameter value a factor value gives (``value`` may be an array)."""
    value = np.asarray(value, dtype=np.float64)
    if mode == "relative":
        return nominal_value * value
    if mode == "additive":
        return nominal_value + value
    return value


def _check_physics(origin: str, f: Factor, nominal_value: float | None) -> None:
    """Every value the factor can take must give an allowed parameter (or mission field)."""
    if f.is_mission:
        _check_mission(origin, f)
        return
    lim = param_limits(f.target)
    for x, field, shown in _support_points(f):
        p = float(to_parameter(f.mode, nominal_value, x))
        if not _inside(p, lim):
            reach = "without bound" if not np.isfinite(p) else f"{p:g}"
            advice = " (truncate it: truncnormal with lower/upper, or a bounded distribution)" \
                if not np.isfinite(x) else ""
            raise _err(origin, f.name, field, shown,
                       f"lets {f.target} reach {reach}{advice}; {f.target} must lie in {_interval_text(lim)}")
        if f.target in INTEGER_FIELDS and isinstance(f.dist, D.Discrete) and abs(p - round(p)) > 1e-9:
            raise _err(origin, f.name, "values", shown, f"gives {f.target} = {p:g}; it must be a whole number")
    if f.target in INTEGER_FIELDS and not isinstance(f.dist, D.Discrete):
        lo, hi = f.dist.support()
        if lo != hi:
            raise _err(origin, f.name, "distribution", f.dist.to_dict()["distribution"],
                       f"{f.target} takes whole numbers only: use distribution = \"discrete\"")
    if f.target == "battery.age_cycles":
        n_nom = float(_nominal_table()["battery.nominal_cycles"]["value"])
        hi_x, hi_field, hi_shown = max(_support_points(f), key=lambda pt: pt[0])
        hi = float(to_parameter(f.mode, nominal_value, hi_x))
        if not hi < 5 * n_nom:
            raise _err(origin, f.name, hi_field, hi_shown,
                       f"lets battery.age_cycles reach {hi:g}; eq 12 f1 = 1 - 0.2 N/N_nom must stay > 0, "
                       f"so N < 5 N_nom = {5 * n_nom:g}")


def _support_points(f: Factor) -> list[tuple[float, str, Any]]:
    """(factor value, spec field that sets it, that field's value) at the ends of the support."""
    if isinstance(f.dist, D.Discrete):
        return [(v, "values", v) for v in f.dist.values]
    lo_field, hi_field = _support_fields(f.dist)
    lo, hi = f.dist.support()
    return [(lo, lo_field, _field_value(f, lo_field)), (hi, hi_field, _field_value(f, hi_field))]


def check_mission_value(field: str, value: float) -> str | None:
    """Why ``mission.<field> = value`` is not allowed (other fields at their defaults), or None.

    Uses ``MissionFactors.validate`` of the synthesizer; while that module is
    missing, the ranges of ``MISSION_RANGES``.
    """
    if not np.isfinite(value):
        return "it must be finite"
    try:
        from ..cycles import synth
    except ImportError:
        lim = MISSION_RANGES.get(field)
        if lim is not None and not _inside(value, lim):
            return f"mission.{field} must lie in {_interval_text(lim)}"
        return None
    try:
        dataclasses.replace(synth.MissionFactors(), **{field: float(value)}).validate()
    except synth.MissionFactorError as e:
        return str(e)
    return None


def _check_mission(origin: str, f: Factor) -> None:
    field = f.mission_field
    defaults = mission_defaults()
    if f.mode != "absolute" and defaults is None:
        return  # cannot map to field values until the synthesizer exists; apply checks them
    base = float(defaults[field]) if f.mode != "absolute" else 0.0
    for x, spec_field, shown in _support_points(f):
        v = float(to_parameter(f.mode, base, x))
        if not np.isfinite(v):
            raise _err(origin, f.name, spec_field, shown, f"lets mission.{field} reach {v:g} (truncate it: "
                       "truncnormal with lower/upper, or a bounded distribution)")
        why = check_mission_value(field, v)
        if why is not None:
            raise _err(origin, f.name, spec_field, shown, f"lets mission.{field} reach {v:g}: {why}")


def _field_value(f: Factor, field: str):
    d = f.dist.to_dict()
    if field == "distribution":
        return d["distribution"]
    if field == "column":
        return d.get("column")
    return d.get(field)


__all__ = ["Spec", "Factor", "SpecError", "load_spec", "resolve_spec", "specs_dirs", "available_specs",
           "param_limits", "to_parameter", "mission_defaults", "INTEGER_FIELDS", "PLAUSIBLE_RANGES",
           "MISSION_RANGES", "KINDS", "MODES"]
