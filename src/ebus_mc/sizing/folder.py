"""Reading a block sweep folder, or a plain sweep folder as a one-trip block, for sizing and the report."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .blocks import Block
from .analysis import RELIABILITIES, block_outcomes, size
from .charging import pack_from_params
from .run import TRIP_OUTPUTS
from ..noise.apply import apply_factors
from ..noise.spec import SpecError, load_spec
from ..params import load_params


class SizingError(ValueError):
    """A folder cannot be sized (message names the file and what is wrong)."""


@dataclasses.dataclass(frozen=True)
class BlockSweep:
    path: Path
    samples: pd.DataFrame      # one row per block (run.py documents the columns)
    block: Block
    manifest: dict[str, Any]
    ocv_coefficients: list[float]
    one_trip: bool             # True when read from a plain sweep folder


def _manifest(folder: Path) -> dict:
    path = folder / "manifest.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SizingError(f"{path}: missing (expected a block sweep or sweep folder)") from None
    except json.JSONDecodeError as e:
        raise SizingError(f"{path}: not valid JSON: {e}") from None


def is_block_folder(folder: str | Path) -> bool:
    """True when ``folder`` holds a block sweep (its manifest says ``"kind": "block"``)."""
    try:
        return json.loads((Path(folder) / "manifest.json").read_text()).get("kind") == "block"
    except (OSError, ValueError, AttributeError):
        return False


def load_block_sweep(folder: str | Path, *, soc_window: tuple[float, float] = (0.10, 0.90),
                     reserve: float = 0.0) -> BlockSweep:
    """A block sweep folder, or a plain sweep folder read as one trip per sample.

    ``soc_window`` and ``reserve`` apply to a plain sweep only (a block folder has its block's).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise SizingError(f"{folder}: not a folder (expected a block sweep or sweep folder)")
    manifest = _manifest(folder)
    sp = folder / "samples.parquet"
    try:
        samples = pd.read_parquet(sp)
    except FileNotFoundError:
        raise SizingError(f"{sp}: missing") from None
    samples = samples.sort_values("sample", kind="stable").reset_index(drop=True)
    if manifest.get("kind") == "block":
        block = Block.from_dict(manifest["block"])
        missing = [c for c in ("trip1_status", "trip1_soc_start", "required_usable_kwh", "pack_capacity_c")
                   if c not in samples.columns]
        if missing:
            raise SizingError(f"{sp}: not a block sweep's samples (no column {missing[0]!r})")
        return BlockSweep(folder, samples, block, manifest, list(manifest["ocv_coefficients"]), False)
    return _one_trip(folder, samples, manifest, soc_window, reserve)


def _one_trip(folder: Path, samples: pd.DataFrame, manifest: dict, soc_window, reserve: float) -> BlockSweep:
    lo, hi = (float(x) for x in soc_window)
    if not 0.0 <= lo < hi <= 1.0:
        raise SizingError(f"soc window {list(soc_window)}: expected 0 <= low < high <= 1")
    sp = folder / "samples.parquet"
    for col in ("status", "min_soc", "final_soc"):
        if col not in samples.columns:
            raise SizingError(f"{sp}: no column {col!r} (expected a sweep's samples)")
    spec_info = manifest.get("spec", {})
    spec_ref = spec_info.get("path") or spec_info.get("name") if isinstance(spec_info, dict) else spec_info
    try:
        spec = load_spec(spec_ref) if spec_ref else None
    except (SpecError, FileNotFoundError) as e:
        raise SizingError(f"{folder / 'manifest.json'}: spec {spec_ref!r} not loadable ({e}): the pack of each "
                          "sample comes from re-applying it") from None
    params = load_params(overrides=manifest.get("params") or None)
    rows = samples[["sample", *[c for c in spec.factor_names if c in samples.columns]]] if spec else samples[["sample"]]
    if spec is not None:
        missing = [c for c in spec.factor_names if c not in samples.columns]
        if missing:
            raise SizingError(f"{sp}: no column for factor {missing[0]!r} of spec '{spec.name}'")
        pb = apply_factors(params, rows, spec, check=False).params
    else:
        pb = params
    n = len(samples)
    pack = pack_from_params(pb, n, 3.65)
    nominal_v = float(np.asarray(params.battery.cell_nominal_voltage_v))
    cycle = manifest.get("cycle", {}).get("name", "cycle") if isinstance(manifest.get("cycle"), dict) else "cycle"
    block = Block(name=f"{folder.name} (one trip)", description="a plain sweep read as a block of one trip",
                  path=str(folder), cycles=(str(cycle),), layover_s=(), charging=(), charger_power_kw=0.0,
                  cv_cell_voltage_v=3.65, layover_aux_kw=0.0, depot_soc=hi, soc_min=lo, soc_max=hi, reserve=reserve)
    cols = {"sample": samples["sample"].to_numpy(), **pack.columns(),
            "capacity_kwh": pack.capacity_c / 3600.0 * pack.cells_series * nominal_v / 1e3,
            "trip1_status": samples["status"].astype(str).to_numpy(),
            "trip1_soc_start": np.broadcast_to(np.asarray(pb.battery.initial_soc, dtype=float), (n,)).copy()}
    for name, col in TRIP_OUTPUTS.items():
        if col in samples.columns:
            cols[f"trip1_{name}"] = samples[col].to_numpy(dtype=float)
    frame = pd.DataFrame(cols)
    frame = pd.concat([frame, block_outcomes(frame, block)], axis=1)
    return BlockSweep(folder, frame, block, manifest,
                      np.asarray(params.battery.ocv_coefficients, dtype=float).tolist(), True)


def size_folder(folder: str | Path, *, reliabilities: Sequence[float] = RELIABILITIES, n_boot: int | None = None,
                seed: int = 0, soc_window: tuple[float, float] = (0.10, 0.90), reserve: float = 0.0) -> dict:
    """``sizing.size`` of a block sweep folder (or of a plain sweep folder, as one trip)."""
    bs = load_block_sweep(folder, soc_window=soc_window, reserve=reserve)
    kw = {} if n_boot is None else {"n_boot": n_boot}
    out = size(bs.samples, bs.block, bs.ocv_coefficients, reliabilities=reliabilities, seed=seed, **kw)
    out["folder"] = str(bs.path)
    out["source"] = "plain sweep (one trip per sample)" if bs.one_trip else "block sweep"
    return out
