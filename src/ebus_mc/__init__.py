"""ebus-mc: energy demand uncertainty of electric city buses, a full dynamic model in JAX.

Importing the package sets the XLA flags (``_xla.py``: host devices, loop kernels) before anything
imports JAX; ``DEFAULT_DT`` and the loop-kernel helpers are re-exported from there.
"""

__version__ = "0.1.0"

# XLA flags are set when _xla is imported, which must happen before anything imports JAX
from ._xla import (DEFAULT_DT, LOOP_KERNEL_BYTES, loop_kernels_active, loop_kernels_requested,  # noqa: F401
                   warn_if_slow_loops)
