import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

# The tests never read or fill the user's compilation cache: a fresh one for this session (subprocesses
# inherit it), removed at the end.
_CACHE = tempfile.mkdtemp(prefix="ebus-mc-test-jax-cache-")
atexit.register(shutil.rmtree, _CACHE, True)
os.environ["EBUS_MC_COMPILE_CACHE"] = _CACHE
os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)

import ebus_mc  # noqa: E402,F401  (before any test imports JAX: it sets the XLA flags and the cache)

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ROOT.parent / "shared" / "cycles"


@pytest.fixture(scope="session")
def shared_cycles() -> Path:
    if not SHARED_CYCLES.is_dir():
        pytest.skip(f"shared cycles folder {SHARED_CYCLES} is absent")
    return SHARED_CYCLES
