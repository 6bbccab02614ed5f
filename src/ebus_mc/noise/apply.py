"""Sampled factor values -> batched parameters (and per-sample mission cycles).

``apply_factors`` gives every parameter a spec varies a leading sample axis of
length n and leaves the others as they are (scalars, or the fixed arrays of
the efficiency map and OCV polynomial), so the model is ``vmap``-ed with the
``in_axes`` of ``batch_axes``: 0 on the batched leaves, None elsewhere. This
is the only place that knows which leaves are batched (brax's
DomainRandomizationVmapWrapper pattern: the sampler decides the batch axes).

Values are checked here, once, before anything is jitted: a parameter made
non-positive, out of range or non-integer raises ``SpecError`` naming the
factor, the sample and the value (``check=False`` skips it, for tests that
push an absurd value through on purpose).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from .. import params as _params
from .limits import COUNT_FIELDS, inside, interval_text, param_limits, to_parameter
from .spec import Spec, SpecError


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


def apply_factors(params: _params.BusParams, table: pd.DataFrame, spec: Spec, *, check: bool = True
                  ) -> _params.BusParams:
    """``params`` with a leading axis of length n on every leaf the spec varies.

    Relative factors multiply the leaf of ``params`` (not of nominal.toml, so a
    modified parameter set is varied around its own values), additive ones add
    to it, absolute ones replace it. Mission factors do not touch ``params``
    (see ``mission_cycles``).
    """
    batched = params
    for path, values in parameter_values(params, table, spec, check=check).items():
        batched = _params.replace_path(batched, path, values)
    return batched


def _axes_of(section, path_prefix: str):
    kwargs = {}
    for f in dataclasses.fields(section):
        leaf = getattr(section, f.name)
        base_ndim = _params.ARRAY_FIELDS.get(f"{path_prefix}.{f.name}", 0)
        kwargs[f.name] = 0 if np.ndim(leaf) == base_ndim + 1 else None
    return type(section)(**kwargs)


def batch_axes(params_batched: _params.BusParams) -> _params.BusParams:
    """The ``vmap`` ``in_axes`` PyTree of ``params_batched``: 0 on batched leaves, None elsewhere.

    A leaf is batched when it has one dimension more than the parameter has
    unbatched (0 for scalars, 1 for the OCV coefficients and the map grids,
    2 for the efficiency map).
    """
    sections = {name: _axes_of(getattr(params_batched, name), name) for name in _params.SECTIONS}
    return _params.BusParams(**sections)


def batch_size(params_batched: _params.BusParams) -> int | None:
    """n of the batched leaves (None if none is batched); raises if they disagree."""
    sizes = set()
    for name in _params.SECTIONS:
        sec, axes = getattr(params_batched, name), getattr(batch_axes(params_batched), name)
        for f in dataclasses.fields(sec):
            if getattr(axes, f.name) == 0:
                sizes.add(int(np.shape(getattr(sec, f.name))[0]))
    if len(sizes) > 1:
        raise ValueError(f"batched parameters disagree on the sample count: {sorted(sizes)}")
    return sizes.pop() if sizes else None


def mission_rows(table: pd.DataFrame, spec: Spec) -> list[dict] | None:
    """Per sample, the MissionFactors fields the spec's mission factors set (None without any).

    Each row is checked with ``MissionFactors.validate`` (all of the sample's
    mission factors together, the rest at their defaults); a bad one raises
    ``SpecError`` naming the sample. NaN for a field whose default is None
    (the nominal row of such a factor) leaves the field unset.
    """
    if not spec.has_mission:
        return None
    from ..cycles import synth

    base = synth.MissionFactors()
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
    ``synthesize(MissionFactors(**defaults, **its factors), seed=base_seed + i)``.
    """
    rows = mission_rows(table, spec)
    if rows is None:
        return None
    from ..cycles import synth

    ids = _sample_ids(table)
    cycles = []
    for i, kwargs in zip(ids, rows):
        try:
            cycles.append(synth.synthesize(synth.MissionFactors(**kwargs), seed=synth.sample_seed(base_seed, i),
                                           name=f"mission-{int(i)}"))
        except synth.MissionFactorError as e:
            raise SpecError(f"spec '{spec.name}': sample {int(i)} ({kwargs}): the synthesizer refused it: {e}") from None
    return cycles


__all__ = ["apply_factors", "batch_axes", "batch_size", "parameter_values", "mission_rows", "mission_cycles"]
