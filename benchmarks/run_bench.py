#!/usr/bin/env python
"""Run the ebus-mc benchmark: the same as `ebus-mc bench`, with the same options.

    python benchmarks/run_bench.py --quick          # about a minute
    python benchmarks/run_bench.py                  # full (15-25 min on 2 cores)
    python benchmarks/run_bench.py --peers --json   # with FASTSim, JSON on stdout

See benchmarks/README.md.
"""

import sys
from pathlib import Path

try:
    import ebus_mc  # noqa: F401  (first: it sets the host device count before JAX loads)
except ImportError:  # run from a checkout without an install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    import ebus_mc  # noqa: F401

from ebus_mc.cli import app

if __name__ == "__main__":
    app(["bench", *sys.argv[1:]], prog_name="run_bench.py")
