"""The one helper every plot module shares: draw on the given Axes, or on a new pyplot figure."""

from __future__ import annotations

# Lazy imports: start-up time: matplotlib loads only when something is drawn


def axes_or_new(ax=None, figsize: tuple[float, float] | None = None):
    """``ax`` itself, or the Axes of a new ``pyplot.subplots(figsize=figsize)`` figure when ``ax`` is None."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax
