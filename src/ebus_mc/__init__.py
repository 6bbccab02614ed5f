"""ebus-mc: energy demand uncertainty of electric city buses, a full dynamic model in JAX.

Importing the package sets the XLA flags (``_xla.py``: host devices, loop kernels) before anything
imports JAX; ``DEFAULT_DT`` and the loop-kernel helpers are re-exported from there.
"""

__version__ = "0.1.0"

# XLA flags are set when _xla is imported, which must happen before anything imports JAX
from ._xla import (DEFAULT_DT, LOOP_KERNEL_BYTES, loop_kernels_active, loop_kernels_requested,  # noqa: F401
                   warn_if_slow_loops)

#: The public API (``ebus_mc.api``), loaded on first use so that ``import ebus_mc`` stays light (the CLI's
#: start-up does not pay for JAX until a command simulates).
__all__ = ["simulate", "sweep", "load_sweep", "network", "load_network_sweep", "SimulationResult", "SweepResult",
           "NetworkResult", "DEFAULT_DT", "__version__"]
_API = {"simulate", "load_sweep", "load_network_sweep", "SimulationResult", "SweepResult", "NetworkResult"}


def __getattr__(name):
    if name in _API:
        from . import api

        return getattr(api, name)
    if name in ("sweep", "network"):  # the modules, callable as ebus_mc.sweep(...) / ebus_mc.network(...)
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'ebus_mc' has no attribute {name!r}")
