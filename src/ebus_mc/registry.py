"""One resolver for every named input: a cycle, a noise spec, a vehicle, a block or a network by name or path.

Every kind is looked up in the same order:

1. a path: an existing file (or folder, for a kind whose entries may be folders) is used as it is; a name
   that looks like a path (a folder separator or one of the kind's suffixes) and does not exist is an error;
2. the folders of ``EBUS_MC_<KIND>_DIR`` (``os.pathsep``-separated; e.g. ``EBUS_MC_CYCLES_DIR``);
3. the package copy: the repository's folder (``cycles/``, ``noise_specs/``; a source checkout) and the
   folder inside the package (``ebus_mc/data/...``; an installed wheel).

The first folder that has the name wins. When nothing matches, the error text is the same for every kind and
lists what exists: ``cycle 'x': not a file and not a built-in cycle (built-ins: best, reference, worst;
searched ...)``. Each kind raises its own error class (``CycleError``, ``SpecError``, ``ParameterError``,
``BlockError``), given by the caller. Standard library only.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_REPOSITORY = _PACKAGE.parents[1]  # src/ebus_mc -> the checkout


@dataclasses.dataclass(frozen=True)
class Kind:
    """A kind of named input: its label in messages, its environment variable, the suffixes of its files (a
    name is the file's stem), its folders in the repository and in the package, built-in names that are other
    files of the package (``aliases``: name -> path inside the package), and whether an entry may be a folder."""

    label: str
    env: str
    suffixes: tuple[str, ...]
    repository: str | None = None
    package: str | None = None
    aliases: tuple[tuple[str, str], ...] = ()
    folders_allowed: bool = False
    hidden: str | None = None  # files whose stem ends so are companions, not entries (a cycle's grade file)


KINDS = {
    "cycle": Kind("cycle", "EBUS_MC_CYCLES_DIR", (".csv", ".parquet", ".pq"), "cycles", "data/cycles",
                  hidden=".grade"),
    "spec": Kind("noise spec", "EBUS_MC_SPECS_DIR", (".toml",), "noise_specs", "data/noise_specs"),
    "vehicle": Kind("vehicle", "EBUS_MC_VEHICLES_DIR", (".toml",), None, "data/vehicles",
                    aliases=(("paper-2018", "data/nominal.toml"),)),
    "block": Kind("block", "EBUS_MC_BLOCKS_DIR", (".toml",), None, "data/blocks"),
    # a GTFS feed: a .zip or an unpacked folder
    "network": Kind("network", "EBUS_MC_NETWORKS_DIR", (".zip",), "networks", "data/networks", folders_allowed=True),
}


def kind_of(kind: str | Kind) -> Kind:
    return kind if isinstance(kind, Kind) else KINDS[kind]


def search_folders(kind: str | Kind) -> list[Path]:
    """The folders searched for built-in names, in order ($EBUS_MC_<KIND>_DIR, repository, package), each once."""
    k = kind_of(kind)
    dirs = [Path(p).expanduser() for p in os.environ.get(k.env, "").split(os.pathsep) if p.strip()]
    dirs += [base / rel for base, rel in ((_REPOSITORY, k.repository), (_PACKAGE, k.package)) if rel]
    out: list[Path] = []
    for d in dirs:
        if d.is_dir() and d.resolve() not in [o.resolve() for o in out]:
            out.append(d)
    return out


def _entry_name(k: Kind, p: Path) -> str | None:
    if p.is_file() and p.suffix.lower() in k.suffixes:
        name = p.stem
    elif k.folders_allowed and p.is_dir():
        name = p.name
    else:
        return None
    if k.hidden and name.endswith(k.hidden):
        return None
    return name


def available(kind: str | Kind) -> dict[str, Path]:
    """Built-in name -> file (or folder), sorted by name; the first folder of ``search_folders`` that has a
    name wins, and the kind's aliases come first."""
    k = kind_of(kind)
    found = {name: _PACKAGE / rel for name, rel in k.aliases if (_PACKAGE / rel).is_file()}
    for d in search_folders(k):
        for p in sorted(d.iterdir()):
            name = _entry_name(k, p)
            if name is not None and name not in found:
                found[name] = p
    return dict(sorted(found.items()))


def looks_like_path(kind: str | Kind, name_or_path) -> bool:
    """A path object, or a string with a folder separator or one of the kind's suffixes."""
    s = str(name_or_path)
    return (isinstance(name_or_path, os.PathLike) or os.sep in s or bool(os.altsep and os.altsep in s)
            or Path(s).suffix.lower() in kind_of(kind).suffixes)


def resolve(kind: str | Kind, name_or_path: str | os.PathLike, error: type[Exception] = LookupError) -> Path:
    """The file (or folder) behind a name or a path, in the module's order; ``error`` (one line) if neither."""
    k = kind_of(kind)
    p = Path(name_or_path).expanduser()
    if p.is_file() or (k.folders_allowed and p.is_dir()):
        return p
    s = str(name_or_path)
    if looks_like_path(k, name_or_path):
        raise error(f"{k.label} file {s}: not found")
    names = available(k)
    if s in names:
        return names[s]
    raise error(f"{k.label} '{s}': not a file and not a built-in {k.label} (built-ins: {', '.join(names) or 'none'}; "
                f"searched {', '.join(str(d) for d in search_folders(k)) or 'no folder'})")


def package_relative(path: Path) -> str | None:
    """``path`` relative to the package folder (``data/nominal.toml``), or None when it lies outside."""
    try:
        return Path(path).resolve().relative_to(_PACKAGE).as_posix()
    except ValueError:
        return None


__all__ = ["Kind", "KINDS", "available", "looks_like_path", "package_relative", "resolve", "search_folders"]
