import os
from pathlib import Path

import pytest

import ebus_mc  # noqa: F401  (before any test imports JAX: it sets the XLA flags)

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ROOT.parent / "shared" / "cycles"


@pytest.fixture(scope="session")
def shared_cycles() -> Path:
    if not SHARED_CYCLES.is_dir():
        pytest.skip(f"shared cycles folder {SHARED_CYCLES} is absent")
    return SHARED_CYCLES
