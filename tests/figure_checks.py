"""What a drawn figure shows, for the report tests: data inside the axes, the units of an axis against its data.

Lines and filled areas are read back from the matplotlib artists in data
coordinates (a horizontal line's x and a vertical line's y are in axes
coordinates and are not checked).
"""

from __future__ import annotations

import numpy as np


def _data_xy(ax, artist):
    """(x, y, check_x, check_y) of a line in data coordinates where its transform is the data's."""
    cx, cy = artist.get_transform().contains_branch_seperately(ax.transData)
    return (np.asarray(artist.get_xdata(), dtype=float), np.asarray(artist.get_ydata(), dtype=float), cx, cy)


def _inside(values: np.ndarray, lo: float, hi: float) -> bool:
    v = values[np.isfinite(values)]
    lo, hi = min(lo, hi), max(lo, hi)
    pad = 1e-9 * max(abs(lo), abs(hi), 1.0)
    return bool(np.all((v >= lo - pad) & (v <= hi + pad)))


def check_axes(ax, where: str = "") -> None:
    """Every line's and filled area's finite data lie within the axes' limits; the y axis has a label."""
    name = f"{where}: '{ax.get_title() or ax.get_ylabel()}'"
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    for line in ax.lines:
        x, y, cx, cy = _data_xy(ax, line)
        if cy:
            assert _inside(y, *ylim), f"{name}: line '{line.get_label()}' leaves the y range {ylim}"
        if cx and cy:  # a line drawn over a window keeps its points inside that window
            assert _inside(x, *xlim), f"{name}: line '{line.get_label()}' leaves the x range {xlim}"
    for coll in ax.collections:
        if not coll.get_transform().contains_branch_seperately(ax.transData)[1]:
            continue
        for path in coll.get_paths():
            assert _inside(path.vertices[:, 1], *ylim), f"{name}: area '{coll.get_label()}' leaves {ylim}"
    assert ax.get_ylabel(), f"{name}: the y axis has no label"


def check_figure(fig, where: str = "") -> list:
    """``check_axes`` on every Axes of ``fig`` that draws something, and an x label on the lowest (panels
    sharing x label only the bottom one); returns those Axes."""
    axes = [ax for ax in fig.axes if ax.lines or ax.collections or ax.patches]
    assert axes, f"{where}: nothing drawn"
    assert axes[-1].get_xlabel(), f"{where}: the x axis has no label"
    for ax in axes:
        check_axes(ax, where)
    return axes


def line_by_label(ax, label: str):
    found = [ln for ln in ax.lines if ln.get_label() == label]
    assert found, f"no line '{label}' in '{ax.get_title()}' (lines: {[ln.get_label() for ln in ax.lines]})"
    return found[0]


def texts(fig) -> str:
    """Every title, axis label, tick label and legend text of ``fig``, lower case, one string."""
    parts = [fig._suptitle.get_text() if getattr(fig, "_suptitle", None) else ""]
    for ax in fig.axes:
        parts += [ax.get_title(loc) for loc in ("left", "center", "right")] + [ax.get_xlabel(), ax.get_ylabel()]
        parts += [t.get_text() for t in ax.get_yticklabels() + ax.get_xticklabels()]
        leg = ax.get_legend()
        if leg is not None:
            parts += [t.get_text() for t in leg.get_texts()] + [leg.get_title().get_text()]
    return "\n".join(parts).lower()
