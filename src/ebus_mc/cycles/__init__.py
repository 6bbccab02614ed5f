"""Drive cycles: the type, readers/writers, statistics, the synthesizer and plots.

``from ebus_mc.cycles import load_cycle, cycle_stats, synthesize, MissionFactors``
"""
# Lazy imports: start-up time: `import ebus_mc.cycles` does not read pandas until a file is read

from .core import (Cycle, CycleError, cumulative_distance_m, elevation_at, elevation_at_time, grade_at,
                   pad_cycles, position_m, resample)


def __getattr__(name):  # lazy: keep `import ebus_mc.cycles` light (no pandas until a file is read)
    if name in ("load_cycle", "save_cycle", "list_cycles", "builtin_dirs"):
        from . import io
        return getattr(io, name)
    if name == "cycle_stats":
        from .stats import cycle_stats
        return cycle_stats
    if name in ("MissionFactors", "synthesize", "PRESETS", "preset"):
        from . import synth
        return getattr(synth, name)
    raise AttributeError(f"module 'ebus_mc.cycles' has no attribute {name!r}")


__all__ = ["Cycle", "CycleError", "cumulative_distance_m", "elevation_at", "elevation_at_time", "grade_at",
           "pad_cycles", "position_m", "resample", "load_cycle", "save_cycle", "list_cycles", "cycle_stats",
           "MissionFactors", "synthesize", "PRESETS", "preset"]
