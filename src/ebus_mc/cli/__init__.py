"""The ``ebus-mc`` command line (``app``; the console script runs ``main``): one module per command
group, shared helpers in ``_common``."""

# Lazy imports: start-up time: `ebus-mc --help` imports every command module (see _common)

from .app import app
from .simulate import SIMULATE_KEYS

__all__ = ["app", "main", "SIMULATE_KEYS"]


def main() -> None:
    """The console script: run ``app``, then leave without the interpreter's teardown.

    A command that imported JAX, SciPy and pandas spends 0.6-0.7 s after its last line in Python's
    finalisation (module teardown, XLA's and LLVM's destructors), measured on the 2-core machine: a tenth
    of a 4096-sample sweep. Once the command has returned (its files closed, its Dask cluster if any shut
    down), the atexit handlers run (thread joins, logging, temporary folders), stdout and stderr are
    flushed, and the process ends with ``os._exit`` and the command's exit code. ``EBUS_MC_FAST_EXIT=0``
    keeps the normal exit. An exception other than SystemExit (a crash, Ctrl-C) exits the normal way."""
    import os
    import sys

    try:
        app()
        code = 0
    except SystemExit as exc:
        code = exc.code
    if os.environ.get("EBUS_MC_FAST_EXIT", "1").strip().lower() in ("0", "false", "no", "off"):
        raise SystemExit(code)
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed pipe: nothing left to say
            pass
    os._exit(code)
