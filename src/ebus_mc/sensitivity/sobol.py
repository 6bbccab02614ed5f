"""Variance-based Sobol' indices (first and total order) with bootstrap confidence intervals.

Design and estimators are SALib's (``SALib.sample.sobol`` = Saltelli's
cross-sampling of a scrambled Sobol' sequence; ``SALib.analyze.sobol`` =
Saltelli 2010 / Jansen estimators), run in the unit cube; the factor transform
is the problem's ``ppf``. Cost: ``n (d + 2)`` runs (``n (2d + 2)`` with second
order).

Reading them: ``S1`` is the share of the output variance a factor explains on
its own; ``ST`` the share it takes part in, interactions included. A factor
with ``ST`` near 0 can be fixed at any value of its range without changing the
output distribution; ``ST - S1`` is its interaction share.

Failed runs: the estimators average over the ``n`` base rows, each a block of
``d + 2`` runs (A, the d cross rows, B). A block with any failed run is
dropped whole, so every estimate uses only complete blocks; how many were
dropped is in ``meta``. Past ``max_failed_fraction`` of the blocks the method
raises rather than report indices conditioned on where the model works.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np
import pandas as pd
from SALib.analyze import sobol as salib_sobol_analyze
from SALib.sample import sobol as salib_sobol_sample

from .core import (DEFAULT_OUTPUTS, Evaluator, SensitivityResult, block_mask, check_failed_blocks,
                   design_table, evaluations_frame, factor_names, failure_meta, rank_table,
                   run_evaluator, salib_problem)


def _power_of_two(n: int) -> int:
    if n < 2:
        raise ValueError(f"Sobol': n = {n} base samples is too few (need >= 2, ideally >= 256)")
    return 1 << (int(n) - 1).bit_length()


def _analysis_seed(seed: int) -> int:
    # SALib's sobol.analyze ignores a falsy seed (0) and then bootstraps unseeded; derive a nonzero one
    return int(np.random.default_rng(seed).integers(1, 2**31 - 1))


def sobol_design(problem, n: int, seed: int = 0, second_order: bool = False) -> np.ndarray:
    """Saltelli design in the unit cube: ``n`` (rounded up to a power of 2) base rows."""
    n = _power_of_two(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # SALib warns on sizes; n is a power of 2 here
        return salib_sobol_sample.sample(salib_problem(problem), n, calc_second_order=second_order,
                                         scramble=True, seed=seed)


def sobol_indices(problem, evaluate: Evaluator, n: int = 1024, *, seed: int = 0,
                  outputs: Sequence[str] = DEFAULT_OUTPUTS, second_order: bool = False,
                  num_resamples: int = 200, conf_level: float = 0.95, max_failed_fraction: float = 0.05,
                  batch_rows: int | None = None, accept: Sequence[str] = ()) -> SensitivityResult:
    """Sobol' S1 and ST (ranked by ST) for each output.

    ``n`` is the number of base samples (rounded up to a power of 2); the
    model runs ``n (d + 2)`` times in one ``evaluate`` call (or batches of
    ``batch_rows``). Table columns: ``value`` (= ST), ``ST``, ``ST_conf``,
    ``S1``, ``S1_conf`` (conf = half-width of the ``conf_level`` bootstrap
    interval), ``interaction`` (= ST - S1). ``accept``: status reasons
    counted as valid when the outputs are finite (see ``sensitivity.core``).
    """
    names = factor_names(problem)
    d = len(names)
    n_base = _power_of_two(n)
    u = sobol_design(problem, n_base, seed=seed, second_order=second_order)
    table = design_table(problem, u)
    res, ok = run_evaluator(evaluate, table, outputs, batch_rows=batch_rows, accept=accept)

    block = (2 * d + 2) if second_order else (d + 2)
    good = block_mask(ok, block)
    n_bad = int((~good).sum())
    fmeta = failure_meta(names, u, res, ok, accept)
    check_failed_blocks("Sobol'", n_bad, good.size, fmeta["n_failed_runs"], fmeta["failure_reasons"],
                        max_failed_fraction,
                        "Saltelli blocks")
    keep_rows = np.repeat(good, block)

    sp = salib_problem(problem)
    tables, notes = {}, []
    for out in outputs:
        y = res[out].to_numpy(dtype=float)[keep_rows]
        rows = pd.DataFrame({"factor": names})
        if np.ptp(y) == 0.0:
            notes.append(f"{out} is constant over the design: every index is 0")
            for col in ("ST", "ST_conf", "S1", "S1_conf"):
                rows[col] = 0.0
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                si = salib_sobol_analyze.analyze(sp, y, calc_second_order=second_order,
                                                 num_resamples=num_resamples, conf_level=conf_level,
                                                 seed=_analysis_seed(seed))
            rows["ST"], rows["ST_conf"] = si["ST"], si["ST_conf"]
            rows["S1"], rows["S1_conf"] = si["S1"], si["S1_conf"]
            if second_order:
                s2 = np.asarray(si["S2"])
                rows["S2_max"] = [np.nanmax(np.abs(np.r_[s2[i, :], s2[:, i]])) for i in range(d)]
        rows["interaction"] = rows["ST"] - rows["S1"]
        tables[out] = rank_table(rows, key="ST", by_abs=False)

    meta = {
        "method": "sobol", "n_base": n_base, "n_requested": int(n), "n_runs": int(len(u)),
        "second_order": second_order, "seed": seed, "num_resamples": num_resamples,
        "conf_level": conf_level, **fmeta,
        "n_blocks": int(good.size), "n_blocks_dropped": n_bad, "max_failed_fraction": max_failed_fraction,
        "estimator": "SALib.analyze.sobol (Saltelli 2010 first order, Jansen total order)",
        "notes": notes + ([f"n rounded up to {n_base} (a power of 2, for the Sobol' sequence's balance)"]
                          if n_base != n else []),
    }
    if n_bad:
        meta["notes"].append(f"{n_bad} of {good.size} Saltelli blocks held a failed run and were dropped "
                             f"whole: indices use {good.sum()} complete blocks")
    return SensitivityResult("sobol", tables, meta, evaluations_frame(names, u, table, res, outputs))


__all__ = ["sobol_indices", "sobol_design"]
