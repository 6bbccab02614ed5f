"""Sampled factor values -> batched parameters with their vmap axes (and per-sample mission cycles).

``apply_factors`` gives every parameter a spec varies a leading sample axis of
length n and leaves the others as they are (scalars, or the fixed arrays of
the efficiency map and OCV polynomial). It returns the batched parameters
together with their ``in_axes`` (a ``Batch``): 0 on the leaves it batched,
None elsewhere, so the model is ``vmap``-ed with axes that come with the
batch instead of being guessed from array shapes later (brax's
DomainRandomizationVmapWrapper pattern: the randomisation returns the vmap
axes alongside the batch). This is the only place that decides which leaves
are batched.

Values are checked here, once, before anything is jitted: a parameter made
non-positive, out of range or non-integer raises ``SpecError`` naming the
factor, the sample and the value (``check=False`` skips it, for tests that
push an absurd value through on purpose).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import numpy as np
import pandas as pd

from .. import params as _params
from .limits import COUNT_FIELDS, inside, interval_text, param_limits, to_parameter
from .spec import Spec, SpecError
from ..cycles import synth


def _sample_ids(table: pd.DataFrame) -> np.ndarray:
    """The sample number of each row: the ``sample`` column, else the index labels."""
    ids = table["sample"].to_numpy() if "sample" in table.columns else table.index.to_numpy()
    if not np.issubdtype(np.asarray(ids).dtype, np.integer):
        raise ValueError("the table's sample numbers (its 'sample' column or index) must be integers")
    return np.asarray(ids, dtype=np.int64)


def _column(table: pd.DataFrame, spec: Spec, name: str) -> np.ndarray:
    if name not in table.columns:
        raise ValueError(f"the sample table has no column '{name}' of spec '{spec.name}' "
                         f"(columns: {', '.join(map(str, table.columns))})")
    return table[name].to_numpy(dtype=np.float64)


def _first_bad(values: np.ndarray, ok: np.ndarray, ids: np.ndarray) -> tuple[int, float]:
    i = int(np.flatnonzero(~ok)[0])
    return int(ids[i]), float(values[i])


def parameter_values(params: _params.BusParams, table: pd.DataFrame, spec: Spec, *, check: bool = True
                     ) -> dict[str, np.ndarray]:
    """Target path -> (n,) float64 parameter values the table's factor columns give."""
    ids = _sample_ids(table)
    out: dict[str, np.ndarray] = {}
    for f in spec.parameter_factors:
        nominal = float(np.asarray(_params.get_path(params, f.target)))
        if np.ndim(_params.get_path(params, f.target)) != 0:
            raise SpecError(f"{f.origin}: factor '{f.name}': {f.target} is already batched in params; "
                            "apply_factors expects unbatched parameters")
        values = to_parameter(f.mode, nominal, _column(table, spec, f.name))
        if check:
            lim = param_limits(f.target)
            ok = inside(values, lim)
            if not ok.all():
                s, v = _first_bad(values, ok, ids)
                raise SpecError(f"{f.origin}: factor '{f.name}': sample {s} gives {f.target} = {v:g}, "
                                f"outside {interval_text(lim)}")
            if f.target in COUNT_FIELDS:
                ok = np.abs(values - np.round(values)) <= 1e-9
                if not ok.all():
                    s, v = _first_bad(values, ok, ids)
                    raise SpecError(f"{f.origin}: factor '{f.name}': sample {s} gives {f.target} = {v:g}, "
                                    "not a whole number")
        out[f.target] = values
    if check and "battery.age_cycles" in out:
        n_nom = out.get("battery.nominal_cycles", float(np.asarray(params.battery.nominal_cycles)))
        ok = out["battery.age_cycles"] < 5 * np.asarray(n_nom)
        if not np.all(ok):
            s, v = _first_bad(out["battery.age_cycles"], np.broadcast_to(ok, ids.shape), ids)
            raise SpecError(f"spec '{spec.name}': sample {s} gives battery.age_cycles = {v:g} >= 5 N_nom: "
                            "eq 12 capacity f1 = 1 - 0.2 N/N_nom would not be positive")
    return out


class Batch(NamedTuple):
    """Batched parameters and the ``vmap`` ``in_axes`` that go with them.

    ``in_axes`` is a ``BusParams`` of the same structure as ``params`` holding
    0 on every leaf with a leading sample axis and None on the leaves shared
    by all samples. It is hashable (frozen dataclasses of 0/None), so it can
    key a cache of compiled functions. Unpacks as ``params, in_axes = batch``.
    """

    params: _params.BusParams
    in_axes: _params.BusParams

    @property
    def n(self) -> int | None:
        """Samples in the batch (the length of its batched leaves); None when no leaf is batched."""
        paths = self.batched_paths
        return int(np.shape(_params.get_path(self.params, paths[0]))[0]) if paths else None

    def take(self, idx) -> "Batch":
        """The samples at positions ``idx`` (an integer array) of the batch; shared leaves stay shared."""
        idx = np.asarray(idx)  # gathered on the host: a device gather compiles a kernel per shard shape
        params = jax.tree_util.tree_map(lambda leaf, a: np.asarray(leaf)[idx] if a == 0 else leaf, self.params,
                                        self.in_axes, is_leaf=lambda x: x is None)
        return Batch(params, self.in_axes)

    def sample(self, i: int) -> _params.BusParams:
        """Unbatched parameters of the sample at position ``i``."""
        return jax.tree_util.tree_map(lambda leaf, a: leaf[i] if a == 0 else leaf, self.params, self.in_axes,
                                      is_leaf=lambda x: x is None)

    def replace(self, path: str, values) -> "Batch":
        """The batch with the leaf at ``path`` set to per-sample ``values`` (n,) and batched."""
        return Batch(_params.replace_path(self.params, path, values), _with_axis(self.in_axes, path))

    @property
    def batched_paths(self) -> tuple[str, ...]:
        """The ``section.field`` paths with a sample axis."""
        return tuple(p for p in _params.field_paths() if _params.get_path(self.in_axes, p) == 0)


def unbatched_axes() -> _params.BusParams:
    """``in_axes`` with every leaf shared (None)."""
    return _params.BusParams(**{name: cls(**{f.name: None for f in dataclasses.fields(cls)})
                                for name, cls in _params.SECTIONS.items()})


def _with_axis(axes: _params.BusParams, path: str) -> _params.BusParams:
    section, name = path.split(".", 1)
    return dataclasses.replace(axes, **{section: dataclasses.replace(getattr(axes, section), **{name: 0})})


def apply_factors(params: _params.BusParams, table: pd.DataFrame, spec: Spec, *, check: bool = True) -> Batch:
    """``Batch(params_batched, in_axes)``: ``params`` with a leading axis of length n = len(table) on every
    leaf the spec varies, and the ``vmap`` axes of exactly those leaves.

    Relative factors multiply the leaf of ``params`` (not of nominal.toml, so a
    modified parameter set is varied around its own values), additive ones add
    to it, absolute ones replace it. Mission factors do not touch ``params``
    (see ``mission_cycles``); a spec of mission factors only gives a batch with
    no batched leaf (the per-sample cycles carry the sample axis).
    """
    batched, axes = params, unbatched_axes()
    for path, values in parameter_values(params, table, spec, check=check).items():
        batched = _params.replace_path(batched, path, values)
        axes = _with_axis(axes, path)
    return Batch(batched, axes)


def mission_base(spec: Spec):
    """The MissionFactors every sample's mission starts from: the synthesizer's reference route with the
    spec's ``[mission]`` fields."""
    return dataclasses.replace(synth.MissionFactors(), **dict(spec.mission_base))


def mission_rows(table: pd.DataFrame, spec: Spec, *, base: synth.MissionFactors | None = None,
                 check: bool = True) -> list[dict] | None:
    """Per sample, the MissionFactors fields the spec's mission factors set (None without any).

    ``base``: the MissionFactors relative factors multiply (default ``mission_base(spec)``; a network sweep's
    driver is ``networks.missions.network_factors``). Each row is checked with ``MissionFactors.validate``
    (all of the sample's mission factors together, the rest at ``base``); a bad one raises ``SpecError``
    naming the sample (``check=False``: not checked, the caller validates each row). NaN for a field whose
    default is None (the nominal row of such a factor) leaves the field unset.
    """
    if not spec.has_mission:
        return None

    base = mission_base(spec) if base is None else base
    ids = _sample_ids(table)
    columns: dict[str, np.ndarray] = {}
    for f in spec.mission_factors:
        default = getattr(base, f.mission_field)
        nominal = 0.0 if f.mode == "absolute" or default is None else float(default)
        columns[f.mission_field] = to_parameter(f.mode, nominal, _column(table, spec, f.name))
    rows = []
    for i in range(len(table)):
        row = {}
        for field, values in columns.items():
            v = float(values[i])
            if np.isnan(v) and getattr(base, field) is None:
                continue
            row[field] = v
        if not check:
            rows.append(row)
            continue
        try:
            dataclasses.replace(base, **row).validate()
        except synth.MissionFactorError as e:
            names = ", ".join(f.name for f in spec.mission_factors)
            raise SpecError(f"spec '{spec.name}': sample {int(ids[i])}: mission factors ({names}): {e}") from None
        rows.append(row)
    return rows


def mission_cycles(table: pd.DataFrame, spec: Spec, base_seed: int = 0) -> list | None:
    """One synthesized ``Cycle`` per sample, or None when the spec has no mission factors.

    Sample i (its ``sample`` column, else its index label, so a chunk of a
    larger table gets the same cycles as the whole) is
    ``synthesize(MissionFactors(**defaults, **its factors), seed=base_seed + i)``
    (``cycles.synth.synthesize_batch``).
    """
    rows = mission_rows(table, spec)
    if rows is None:
        return None

    try:
        return synth.synthesize_batch(rows, base_seed=base_seed, base=mission_base(spec), samples=_sample_ids(table))
    except synth.MissionFactorError as e:
        raise SpecError(f"spec '{spec.name}': {e}") from None

__all__ = ["Batch", "apply_factors", "unbatched_axes", "parameter_values", "mission_rows", "mission_cycles"]
