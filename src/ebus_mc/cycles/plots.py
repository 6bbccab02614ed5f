"""Cycle plots in the style of the paper's Fig. 11: speed and elevation against time.

Plot functions take data and an optional matplotlib ``Axes`` and return the
``Axes`` they drew on (SALib ``plotting/bar.py`` style); they never call
``show`` or ``savefig``. ``save_cycle_png`` is the thin convenience the CLI uses.
"""

from __future__ import annotations

# Lazy imports: start-up time: matplotlib loads only when something is drawn

from pathlib import Path

import numpy as np

from .._axes import axes_or_new
from .core import Cycle, elevation_at_time


def plot_cycle(cycle: Cycle, ax=None, *, elevation: bool = True, speed_color: str = "tab:blue",
               elevation_color: str = "tab:brown", label: str | None = None):
    """Speed (km/h) against time on ``ax``; elevation (m, at the commanded position) on a twin axis.

    Returns ``ax`` (the speed axis). The elevation axis, when drawn, is
    ``ax.elevation_axes`` (also reachable as the twin sharing ``ax``'s x axis).
    """
    ax = axes_or_new(ax, figsize=(10, 3.6))
    t = np.asarray(cycle.time_s)
    ax.plot(t, np.asarray(cycle.speed_mps) * 3.6, color=speed_color, lw=0.9, label=label or f"{cycle.name} speed")
    ax.set_xlabel("Time (s)")
    ax.set_ylabel("Speed (km/h)", color=speed_color)
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    title = cycle.name + (" (synthesized)" if cycle.synthesized else "")
    ax.set_title(title)
    if elevation:
        ax2 = ax.twinx()
        ax2.plot(t, elevation_at_time(cycle), color=elevation_color, lw=1.2, label=f"{cycle.name} elevation")
        ax2.set_ylabel("Elevation (m, from start)", color=elevation_color)
        ax.elevation_axes = ax2
    return ax


def plot_cycles(cycles: list[Cycle], axes=None):
    """Several cycles stacked (e.g. best and worst, as Fig. 11); returns the array of speed axes."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(len(cycles), 1, figsize=(10, 3.2 * len(cycles)), squeeze=False)
        axes = axes[:, 0]
    for c, ax in zip(cycles, axes):
        plot_cycle(c, ax)
    return axes


def save_cycle_png(cycle: Cycle, path: str | Path, dpi: int = 120) -> Path:
    """Draw ``plot_cycle`` on a new figure and write it as PNG (headless backend)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 3.6))
    plot_cycle(cycle, ax)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    plt.close(fig)
    return p


__all__ = ["plot_cycle", "plot_cycles", "save_cycle_png"]
