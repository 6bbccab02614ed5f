"""Writing cycle files (CSV or Parquet, the formats ``cycles.io`` reads; cycles/README.md): fixed decimals in
CSV (byte for byte reproducible), float64 in Parquet, the grade by position in a sidecar file or inline."""

from __future__ import annotations

# Lazy imports: start-up time: pyarrow loads only when a Parquet file is written

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .. import registry
from .core import Cycle, CycleError, cumulative_distance_m

SUFFIXES = registry.KINDS["cycle"].suffixes
SIDECAR_TAG = registry.KINDS["cycle"].hidden  # <stem>.grade.<suffix>: the grade by position of <stem>


def _fmt(values: np.ndarray, decimals: int) -> list[str]:
    out = []
    for s in np.char.mod(f"%.{decimals}f", np.asarray(values, dtype=float)).tolist():
        if s.startswith("-") and float(s) == 0.0:  # no "-0.0000"
            s = s[1:]
        out.append(s)
    return out


def jsonable(x: Any) -> Any:
    """``x`` with NumPy scalars and arrays, tuples and paths turned into what ``json`` writes."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, Path):
        return str(x)
    return x


def _header(cycle: Cycle) -> dict[str, Any]:
    meta = {k: v for k, v in cycle.meta.items() if k not in ("file", "grade_source")}
    return {"name": cycle.name, "source": cycle.source, "synthesized": bool(cycle.synthesized),
            "meta": jsonable(meta)}


def _write_csv(path: Path, columns: dict[str, list[str]], header: dict[str, Any], note: str) -> None:
    lines = [f"# ebus-mc {note} (format: cycles/README.md)"]
    for k in ("name", "source", "synthesized"):
        if k in header:
            v = header[k]
            lines.append(f"# {k}: {str(v).lower() if isinstance(v, bool) else v}")
    if header.get("meta"):
        lines.append("# meta: " + json.dumps(header["meta"], sort_keys=True, separators=(",", ":")))
    names = list(columns)
    lines.append(",".join(names))
    rows = zip(*(columns[n] for n in names))
    lines.extend(",".join(r) for r in rows)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", newline="\n")


def _write_parquet(path: Path, columns: dict[str, np.ndarray], header: dict[str, Any]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(columns)
    md = {b"ebus_mc": json.dumps(jsonable(header), sort_keys=True).encode()}
    pq.write_table(table.replace_schema_metadata(md), path)


def save_cycle(cycle: Cycle, path: str | os.PathLike, grade: str = "sidecar") -> list[Path]:
    """Write a cycle to CSV or Parquet (by the suffix); returns the files written.

    ``grade="sidecar"`` (default) writes the exact grade table to
    ``<stem>.grade.<suffix>`` next to the file (distance_m, grade), so that a
    load returns the same grade by position. ``grade="inline"`` writes one
    file with ``distance_m`` and ``grade`` per time row (grade looked up at the
    commanded position: a coarser table where the bus is fast, but a single
    file); any old sidecar of that name is then removed so it cannot override.
    CSV is written with fixed decimals (time 3, speed m/s 4, aux kW 4,
    distance 3, grade 6), byte-for-byte reproducible; Parquet keeps float64.
    """
    p = Path(path)
    suf = p.suffix.lower()
    if suf not in SUFFIXES:
        raise CycleError(f"save_cycle: {p}: unknown file type '{p.suffix}' (expected .csv or .parquet)")
    if grade not in ("sidecar", "inline"):
        raise CycleError(f"save_cycle: grade must be 'sidecar' or 'inline', got {grade!r}")
    p.parent.mkdir(parents=True, exist_ok=True)
    header = _header(cycle)
    cols: dict[str, np.ndarray] = {"time_s": np.asarray(cycle.time_s, float),
                                   "speed_mps": np.asarray(cycle.speed_mps, float)}
    if grade == "inline":
        pos = cumulative_distance_m(cycle.time_s, cycle.speed_mps)
        cols["distance_m"] = pos
        cols["grade"] = np.interp(pos, cycle.grade_distance_m, cycle.grade)
    if cycle.aux_power_w is not None:
        cols["aux_power_kw"] = np.asarray(cycle.aux_power_w, float) / 1000.0
    if cycle.stop is not None:
        cols["stop"] = np.asarray(cycle.stop, dtype=bool)
    written = [p]
    side = p.with_name(p.stem + SIDECAR_TAG + p.suffix)
    if suf == ".csv":
        dec = {"time_s": 3, "speed_mps": 4, "distance_m": 3, "grade": 6, "aux_power_kw": 4}
        text = {k: (["1" if b else "0" for b in v] if k == "stop" else _fmt(v, dec[k])) for k, v in cols.items()}
        _write_csv(p, text, header, "cycle")
        if grade == "sidecar":
            _write_csv(side, {"distance_m": _fmt(cycle.grade_distance_m, 3), "grade": _fmt(cycle.grade, 6)},
                       {"name": cycle.name + SIDECAR_TAG}, "grade by position, sidecar of the cycle file with this stem")
    else:
        _write_parquet(p, cols, header)
        if grade == "sidecar":
            _write_parquet(side, {"distance_m": np.asarray(cycle.grade_distance_m, float),
                                  "grade": np.asarray(cycle.grade, float)}, {"name": cycle.name + SIDECAR_TAG})
    if grade == "sidecar":
        written.append(side)
    elif side.exists():
        side.unlink()
    return written


__all__ = ["save_cycle", "jsonable", "SUFFIXES", "SIDECAR_TAG"]
