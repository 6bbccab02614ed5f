"""`ebus-mc sensitivity` (owned by the sensitivity work)."""


def sensitivity() -> None:
    """Rank the noise factors of a spec (not built yet)."""
    raise SystemExit("sensitivity: not built yet")
