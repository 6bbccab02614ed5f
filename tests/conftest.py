import os
import ebus_mc  # noqa: F401  (first: sets the XLA flags before any test imports JAX)
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ROOT.parent / "shared" / "cycles"


@pytest.fixture(scope="session")
def shared_cycles() -> Path:
    if not SHARED_CYCLES.is_dir():
        pytest.skip(f"shared cycles folder {SHARED_CYCLES} is absent")
    return SHARED_CYCLES
