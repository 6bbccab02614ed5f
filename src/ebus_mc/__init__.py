"""ebus-mc: energy demand uncertainty of electric city buses, a full dynamic model in JAX.

Importing the package makes JAX expose one CPU device per core (set before
JAX is imported; an XLA_FLAGS already naming a device count is respected),
because sharding the sample axis over host devices is 2-4x faster than one
device splitting each kernel across threads (shared/PERFORMANCE.md).
``--xla_cpu_prefer_vector_width=512`` measured within noise here, so it is
left to the user; fast-math is not enabled: it assumes no NaN, which
per-sample NaN flagging needs.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

#: Default time step (s) of the semi-implicit integrator: energy per km within 0.03 % of RK4 at 1 ms on the
#: reference cycle and 0.012 percentage points from 10 ms, at half the cost (step study in docs/model.md).
DEFAULT_DT = 0.02


def _configure_host_devices() -> None:
    if "jax" in _sys.modules:
        return  # too late to change; the engine uses whatever devices exist
    flags = _os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = _os.cpu_count() or 1
        n = int(_os.environ.get("EBUS_MC_DEVICES", n))
        flags += f" --xla_force_host_platform_device_count={max(n, 1)}"
    _os.environ["XLA_FLAGS"] = flags.strip()


_configure_host_devices()
