"""ebus-mc: energy demand uncertainty of electric city buses, a full dynamic model in JAX.

Both CPU cores are used by running the shards of each chunk in concurrent
threads on JAX's CPU device (``engine.py``): one compile, and measured as
fast as one host device per core. ``EBUS_MC_DEVICES=N`` (read here, before
JAX is imported) still makes JAX expose N host devices, and
``EBUS_MC_THREADS`` sets the number of concurrent shards; results are the
same bit for bit either way. ``--xla_cpu_prefer_vector_width=512`` measured
within noise, so it is left to the user; fast-math is not enabled: it assumes
no NaN, which per-sample NaN flagging needs.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

#: Default time step (s) of the semi-implicit integrator: energy per km within 0.03 % and peak power within
#: 0.3 % of RK4 at 1 ms on the reference, best and worst cycles, at half the cost of 10 ms (docs/model.md).
DEFAULT_DT = 0.02


def _configure_host_devices() -> None:
    if "jax" in _sys.modules:
        return  # too late to change; the engine uses whatever devices exist
    flags = _os.environ.get("XLA_FLAGS", "")
    n = _os.environ.get("EBUS_MC_DEVICES")
    if n and "xla_force_host_platform_device_count" not in flags:
        flags += f" --xla_force_host_platform_device_count={max(int(n), 1)}"
        _os.environ["XLA_FLAGS"] = flags.strip()


_configure_host_devices()
