"""Morris elementary-effects screening (mu*, sigma) in quantile space.

SALib samples ``r`` one-at-a-time trajectories on a ``p``-level grid of the
unit cube (``SALib.sample.morris``) and computes the statistics
(``SALib.analyze.morris``). Cost: ``r (d + 1)`` runs.

Grid placement: SALib's levels include 0 and 1, where an unbounded
distribution's ppf is infinite. The design is therefore pulled into the cube,
``u' = margin + (1 - 2 margin) u``, with ``margin`` = 0.01 by default (p = 4:
quantile levels 0.01, 0.337, 0.663, 0.99, the step 0.653 of the quantile
range, close to SALib's 2/3). ``margin = 1/(2p)`` would put the levels at the
midpoints of p equal-probability cells, but then the step is always exactly
1/2, which aliases periodic effects (Ishigami's sin^2(x2) shows mu* = 0).
The effects are divided by the map's slope ``1 - 2 margin``, so an
elementary effect is "change of the output per unit change of the factor's
quantile level": comparable across factors whatever their units. For a
linear ``y = c x`` with ``x`` uniform on [lo, hi], mu* = |c| (hi - lo) and
sigma = 0.

Reading them: ``mu*`` (mean |effect|) ranks overall influence; ``sigma``
(spread of the effects) is large for a factor that is non-linear or
interacts; ``mu`` much smaller than ``mu*`` means effects of both signs.

Failed runs: a trajectory with a failed run is dropped whole (its effects
need every point), counted in ``meta``; past ``max_failed_fraction`` it raises.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np
import pandas as pd
from SALib.analyze import morris as salib_morris_analyze
from SALib.sample import morris as salib_morris_sample

from .core import (DEFAULT_OUTPUTS, Evaluator, SensitivityError, SensitivityResult, block_mask,
                   check_failed_blocks, design_table, evaluations_frame, factor_names, failure_meta,
                   rank_table, run_evaluator, salib_problem)


#: Quantile margin of the Morris grid (levels from 0.01 to 0.99).
DEFAULT_MARGIN = 0.01


def grid_margin(levels: int, margin: float | None = None) -> float:
    """The margin of the level grid: :data:`DEFAULT_MARGIN` unless given."""
    m = DEFAULT_MARGIN if margin is None else float(margin)
    if not 0.0 < m < 0.5:
        raise SensitivityError(f"Morris: margin = {m} must lie in (0, 0.5)")
    return m


def to_unit_levels(u: np.ndarray, levels: int, margin: float | None = None) -> np.ndarray:
    """Map SALib's Morris grid {0, 1/(p-1), ..., 1} to ``margin + (1 - 2 margin) u`` (see module doc)."""
    m = grid_margin(levels, margin)
    return m + (1.0 - 2.0 * m) * np.asarray(u, float)


def morris_design(problem, trajectories: int, levels: int = 4, seed: int = 0) -> np.ndarray:
    """SALib's Morris trajectories in the unit cube (levels 0..1; apply :func:`to_unit_levels`)."""
    if levels < 2 or levels % 2:
        raise SensitivityError(f"Morris: levels = {levels} must be an even number >= 2")
    if trajectories < 2:
        raise SensitivityError(f"Morris: trajectories = {trajectories} is too few (need >= 2)")
    return salib_morris_sample.sample(salib_problem(problem), int(trajectories), num_levels=levels, seed=seed)


def morris_screening(problem, evaluate: Evaluator, trajectories: int = 40, *, levels: int = 4,
                     margin: float | None = None, seed: int = 0, outputs: Sequence[str] = DEFAULT_OUTPUTS, num_resamples: int = 200,
                     conf_level: float = 0.95, max_failed_fraction: float = 0.05,
                     batch_rows: int | None = None, accept: Sequence[str] = ()) -> SensitivityResult:
    """Morris mu*, mu, sigma and mu*_conf (ranked by mu*) for each output.

    Effects are per unit of quantile level (see the module docstring). Table
    columns: ``value`` (= mu_star), ``mu_star``, ``mu_star_conf`` (half-width
    of the bootstrap interval), ``mu``, ``sigma``.
    """
    names = factor_names(problem)
    d = len(names)
    x_salib = morris_design(problem, trajectories, levels=levels, seed=seed)
    u = to_unit_levels(x_salib, levels, margin)
    slope = 1.0 - 2.0 * grid_margin(levels, margin)  # du'/du: SALib's effects are per unit of u, ours of u'
    table = design_table(problem, u)
    res, ok = run_evaluator(evaluate, table, outputs, batch_rows=batch_rows, accept=accept)

    good = block_mask(ok, d + 1)
    n_bad = int((~good).sum())
    fmeta = failure_meta(names, u, res, ok, accept)
    check_failed_blocks("Morris", n_bad, good.size, fmeta["n_failed_runs"], fmeta["failure_reasons"],
                        max_failed_fraction,
                        "trajectories")
    keep_rows = np.repeat(good, d + 1)
    if good.sum() < 2:
        raise SensitivityError(f"Morris: only {good.sum()} complete trajectories; need >= 2")

    sp = salib_problem(problem)
    tables = {}
    for out in outputs:
        y = res[out].to_numpy(dtype=float)[keep_rows]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            si = salib_morris_analyze.analyze(sp, x_salib[keep_rows], y, num_resamples=num_resamples,
                                              conf_level=conf_level, num_levels=levels, seed=seed)
        rows = pd.DataFrame({
            "factor": names,
            "mu_star": np.asarray(si["mu_star"], float) / slope,
            "mu_star_conf": np.asarray(si["mu_star_conf"], float) / slope,
            "mu": np.asarray(si["mu"], float) / slope,
            "sigma": np.asarray(si["sigma"], float) / slope,
        })
        tables[out] = rank_table(rows, key="mu_star", by_abs=False)

    meta = {
        "method": "morris", "trajectories": int(trajectories), "levels": levels,
        "margin": grid_margin(levels, margin),
        "grid": [float(v) for v in to_unit_levels(np.linspace(0, 1, levels), levels, margin)],
        "step": float(slope * levels / (2 * (levels - 1))), "n_runs": int(len(u)), "seed": seed,
        "num_resamples": num_resamples, "conf_level": conf_level, **fmeta,
        "n_trajectories_dropped": n_bad,
        "max_failed_fraction": max_failed_fraction,
        "units": "output change per unit change of the factor's quantile level",
        "notes": ([f"{n_bad} of {good.size} trajectories held a failed run and were dropped whole"]
                  if n_bad else []),
    }
    return SensitivityResult("morris", tables, meta, evaluations_frame(names, u, table, res, outputs))


__all__ = ["morris_screening", "morris_design", "to_unit_levels", "grid_margin"]
