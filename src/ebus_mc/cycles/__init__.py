from .core import Cycle, CycleError
