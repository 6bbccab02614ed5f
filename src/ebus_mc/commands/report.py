"""`ebus-mc report DIR` (owned by the reports work)."""


def report() -> None:
    """Turn a sweep folder into figures and an index.html (not built yet)."""
    raise SystemExit("report: not built yet")
