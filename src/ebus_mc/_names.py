"""The one way an error message suggests a name: the closest known names by ``difflib`` (no JAX, no numpy)."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def close_names(name: str, known: Iterable[str], n: int = 1, cutoff: float = 0.6) -> list[str]:
    """Up to ``n`` known names closest to ``name`` (difflib's similarity ratio >= ``cutoff``), best first.

    A dotted ``section.field`` name is also matched by its last part against the known names' last parts, so
    ``pasenger_mass_kg`` finds ``vehicle.passenger_mass_kg``.
    """
    known = list(dict.fromkeys(str(k) for k in known))
    found = difflib.get_close_matches(str(name), known, n=n, cutoff=cutoff)
    if found:
        return found
    tails: dict[str, str] = {}
    for k in known:
        tails.setdefault(k.rsplit(".", 1)[-1], k)
    tail = str(name).rsplit(".", 1)[-1]
    return [tails[t] for t in difflib.get_close_matches(tail, list(tails), n=n, cutoff=cutoff)]


def did_you_mean(name: str, known: Iterable[str], quote: str = "'") -> str:
    """`` (did you mean 'x'?)`` for the closest known name, or "" when none is close."""
    found = close_names(name, known)
    return f" (did you mean {quote}{found[0]}{quote}?)" if found else ""
