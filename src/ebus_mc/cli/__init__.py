"""The ``ebus-mc`` command line (``app``): one module per command group, shared helpers in ``_common``."""

from .app import app
from .simulate import SIMULATE_KEYS

__all__ = ["app", "SIMULATE_KEYS"]
