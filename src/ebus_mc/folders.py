"""Which kind of results folder a path is, and what to tell a user who gave one command another's folder.

Kinds, from the files each command writes (docs/INTERFACES.md):

- ``sweep`` / ``block``: a finished ``ebus-mc sweep`` / ``ebus-mc block`` folder (``manifest.json``, with
  ``"kind": "block"`` for a block sweep);
- ``unfinished``: ``chunks/settings.json`` but no ``manifest.json`` yet: a sweep or block sweep that was
  stopped (interrupted, killed, out of time); rerunning its command resumes it from its finished chunks;
- ``sensitivity``: an ``ebus-mc sensitivity`` output (``sensitivity.json`` and ``meta.json``);
- ``other``: none of these.

Plain Python, JSON and the vehicle files (no pandas, no JAX): the commands call it before they read
anything heavy.
"""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path
from typing import Any

from .params import DEFAULT_VEHICLE, identify_vehicle


def folder_kind(folder: str | Path) -> str:
    """``sweep``, ``block``, ``unfinished``, ``sensitivity`` or ``other`` (see the module docstring)."""
    folder = Path(folder)
    manifest = folder / "manifest.json"
    if manifest.is_file():
        try:
            kind = json.loads(manifest.read_text()).get("kind")
        except (OSError, ValueError, AttributeError):
            kind = None
        return "block" if kind == "block" else "sweep"
    if (folder / "chunks" / "settings.json").is_file():
        return "unfinished"
    if (folder / "sensitivity.json").is_file() and (folder / "meta.json").is_file():
        return "sensitivity"
    return "other"


def _settings(folder: Path) -> dict[str, Any]:
    try:
        data = json.loads((folder / "chunks" / "settings.json").read_text())
    except (OSError, ValueError):
        return {}
    settings = data.get("settings", data) if isinstance(data, dict) else {}
    return settings if isinstance(settings, dict) else {}


def resume_command(folder: str | Path) -> str:
    """The command that resumes the unfinished sweep or block sweep in ``folder`` (from its settings)."""
    folder = Path(folder)
    s = _settings(folder)
    spec = s.get("spec") if isinstance(s.get("spec"), dict) else {}
    words = ["ebus-mc"]
    if s.get("kind") == "block":
        block = s.get("block") if isinstance(s.get("block"), dict) else {}
        words += ["block", str(block.get("path") or block.get("name") or "BLOCK")]
    else:
        cycle = s.get("cycle") if isinstance(s.get("cycle"), dict) else {}
        words += ["sweep", "--cycle", str(cycle.get("name", "CYCLE"))]
    words += ["--spec", str(spec.get("name") or spec.get("path") or "SPEC")]
    params = s.get("params")
    same = ""
    if isinstance(params, dict) and params:
        vehicle, differs = identify_vehicle(params)
        if vehicle not in ("custom parameters", DEFAULT_VEHICLE):
            words += ["--vehicle", vehicle]
        if vehicle == "custom parameters" or differs:
            same = " with the same --vehicle, --params and --set as before"
    words += ["-n", str(s.get("n", "N")), "--sampler", str(s.get("sampler", "sobol")), "--seed",
              str(s.get("seed", 0)), "--out", str(folder)]
    return shlex.join(words) + same


def progress_text(folder: str | Path) -> str:
    """``k of m chunks`` finished in an unfinished folder (m from its settings, when it says)."""
    folder = Path(folder)
    s = _settings(folder)
    done = sum(1 for _ in (folder / "chunks").rglob("chunk_*.parquet"))
    try:
        per_run = math.ceil(int(s["n"]) / int(s["chunk_size"]))
        runs = len(s["block"]["cycles"]) if s.get("kind") == "block" else 1
        return f"{done} of {per_run * runs} chunks"
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return f"{done} chunks"


def wrong_folder_message(folder: str | Path, expected: str) -> str | None:
    """What to say when ``folder`` is not the finished ``expected`` folder ("sweep" or "sweep or block"),
    or None when it is one (or when nothing better than the reader's own message can be said)."""
    folder = Path(folder)
    kind = folder_kind(folder)
    if kind == "unfinished":
        what = "block sweep" if _settings(folder).get("kind") == "block" else "sweep"
        return (f"{folder}: an unfinished {what} ({progress_text(folder)} done, no manifest.json yet); resume "
                f"it with the command that started it, which keeps the finished chunks: {resume_command(folder)}")
    if kind == "sensitivity":
        return (f"{folder}: a sensitivity folder (ebus-mc sensitivity), not a {expected} folder; to show it in a "
                f"report, give the report its sweep folder and this one as --sensitivity: "
                f"ebus-mc report SWEEP_DIR --sensitivity {shlex.quote(str(folder))}")
    return None


__all__ = ["folder_kind", "resume_command", "progress_text", "wrong_folder_message"]
