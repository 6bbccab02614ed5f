"""The one evaluation path every design-based method shares, and the result type.

A *problem* is any object with ``factor_names`` (list of str) and
``ppf(u) -> DataFrame`` mapping a unit-cube design ``u`` of shape (n, d) to a
factor table (one column per factor, in the factor's own units). A noise
``Spec`` is one; so is the tiny Ishigami object of the tests. OAT also uses
``nominal_row(params)`` and ``quantile_row(name, q, params)`` when the problem
has them (a Spec does), and falls back to the median (``ppf(0.5)``) otherwise.

An *evaluator* is a callable ``evaluate(table) -> DataFrame`` returning one row
per table row with the output columns and, optionally, ``status`` (``"ok"`` or
the reasons a run failed). The default evaluator is the bus model through
``ebus_mc.engine.evaluate`` (:func:`bus_evaluator`); tests inject analytic
functions into exactly the same code.

A row *fails* when its ``status`` is not ``"ok"`` or any requested output is
not finite. Failed rows are never averaged in: each method says what it does
with them (Sobol' and Morris drop whole blocks/trajectories and report how
many, or raise past a threshold). ``accept`` names status reasons to count
as valid when the outputs are finite, e.g. ``("voltage_limit",)``: the bus
drove the cycle but its battery reached the cut-off and derated power, a
physical outcome rather than a numerical failure. Accepted rows are counted
in ``meta["n_accepted_flagged"]``; a non-finite output is never accepted.
"""

from __future__ import annotations

# Lazy imports: start-up time: the engine (JAX) loads only for the bus evaluator

import dataclasses
import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

#: Outputs ranked by default (names of ``ebus_mc.model.SCALAR_OUTPUTS``).
DEFAULT_OUTPUTS: tuple[str, ...] = ("energy_per_km_kwh", "peak_power_kw", "min_soc")

#: Method names, in the order ``--method all`` runs them.
METHODS: tuple[str, ...] = ("sobol", "morris", "oat", "grad", "corr")

Evaluator = Callable[[pd.DataFrame], pd.DataFrame]


class SensitivityError(RuntimeError):
    """A sensitivity run cannot give an honest answer (too many failed runs, bad input)."""


@dataclasses.dataclass
class SensitivityResult:
    """Rankings of one method: per output, a table in rank order.

    Every table has the columns ``rank`` (1 = most influential), ``factor``
    and ``value`` (the index the ranking is by), then method-specific columns
    (confidence half-widths, low/high outputs, ...). ``meta`` records what was
    run (design size, seed, failures, notes); ``evaluations`` the design rows
    that were evaluated (unit-cube coordinates ``u.<factor>``, factor values,
    outputs, status), where the method ran the model.
    """

    method: str
    tables: dict[str, pd.DataFrame]
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)
    evaluations: pd.DataFrame | None = None

    @property
    def outputs(self) -> list[str]:
        return list(self.tables)

    def top(self, output: str, k: int = 5) -> list[str]:
        """Names of the ``k`` most influential factors for ``output``."""
        return list(self.tables[output]["factor"].head(k))

    def to_dict(self) -> dict[str, list[dict[str, Any]]]:
        """``{output: [{"factor": ..., "value": ..., ...}, ...]}`` in rank order, JSON-able."""
        return {out: [_jsonable_row(r) for r in table.to_dict(orient="records")]
                for out, table in self.tables.items()}


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return [_jsonable(v) for v in x.tolist()]
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _jsonable_row(row: Mapping) -> dict:
    return {k: _jsonable(v) for k, v in row.items()}


def jsonable(x: Any) -> Any:
    """NumPy scalars/arrays to Python, NaN/inf to None (strict JSON)."""
    return _jsonable(x)


def results_to_dict(results: Mapping[str, SensitivityResult]) -> dict[str, dict[str, list[dict]]]:
    """``{"sobol": {"energy_per_km_kwh": [{"factor": ..., "value": ...}, ...]}, "morris": ...}``."""
    return {method: res.to_dict() for method, res in results.items()}


def rank_table(rows: pd.DataFrame, key: str = "value", by_abs: bool = True) -> pd.DataFrame:
    """Sort by |key| (or key) descending, NaN last, and put ``rank, factor, value`` first."""
    rows = rows.copy()
    if key != "value":
        rows["value"] = rows[key]
    order = rows["value"].abs() if by_abs else rows["value"]
    rows = rows.assign(_order=order.fillna(-np.inf)).sort_values("_order", ascending=False, kind="stable")
    rows = rows.drop(columns="_order").reset_index(drop=True)
    rows.insert(0, "rank", np.arange(1, len(rows) + 1))
    cols = ["rank", "factor", "value"] + [c for c in rows.columns if c not in ("rank", "factor", "value")]
    return rows[cols]


# ---------------------------------------------------------------------------------------------
# the evaluation path: u -> problem.ppf -> table -> evaluate -> outputs
# ---------------------------------------------------------------------------------------------

def factor_names(problem) -> list[str]:
    names = list(problem.factor_names)
    if not names:
        raise SensitivityError("the problem has no factors (factor_names is empty)")
    if len(set(names)) != len(names):
        raise SensitivityError(f"factor names repeat: {names}")
    return names


def salib_problem(problem) -> dict:
    """SALib problem over the unit cube: the factor transform stays in ``problem.ppf``."""
    names = factor_names(problem)
    return {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names)}


def design_table(problem, u: np.ndarray) -> pd.DataFrame:
    """``problem.ppf(u)`` as a DataFrame with one column per factor, checked finite."""
    names = factor_names(problem)
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != len(names):
        raise SensitivityError(f"design has shape {u.shape}, expected (n, {len(names)})")
    table = problem.ppf(u)
    if not isinstance(table, pd.DataFrame):
        table = pd.DataFrame(np.asarray(table), columns=names)
    missing = [n for n in names if n not in table.columns]
    if missing:
        raise SensitivityError(f"problem.ppf returned no column for factor(s) {missing}")
    if len(table) != len(u):
        raise SensitivityError(f"problem.ppf returned {len(table)} rows for {len(u)} design points")
    table = table.reset_index(drop=True)
    for name in names:
        col = table[name]
        if pd.api.types.is_numeric_dtype(col) and not np.all(np.isfinite(col.to_numpy(dtype=float))):
            bad = int(np.flatnonzero(~np.isfinite(col.to_numpy(dtype=float)))[0])
            raise SensitivityError(f"factor '{name}': ppf gave a non-finite value {col.iloc[bad]!r} at "
                                   f"u = {u[bad, names.index(name)]!r} (row {bad})")
    return table


def status_ok(status: pd.Series, accept: Sequence[str] = ()) -> np.ndarray:
    """True where every ``;``-joined reason of ``status`` is ``ok`` or in ``accept``."""
    allowed = {"ok", *accept}
    return np.array([all(r in allowed for r in str(s).split(";")) for s in status], dtype=bool)


def run_evaluator(evaluate: Evaluator, table: pd.DataFrame, outputs: Sequence[str],
                  batch_rows: int | None = None, accept: Sequence[str] = ()) -> tuple[pd.DataFrame, np.ndarray]:
    """Evaluate ``table`` (in batches of ``batch_rows`` if given).

    Returns (results with the output columns and ``status``, boolean mask of
    rows that are valid: status ``"ok"`` or only ``accept``-ed reasons, and
    every requested output finite).
    """
    if batch_rows is None or batch_rows >= len(table):
        chunks = [table]
    else:
        chunks = [table.iloc[i:i + batch_rows].reset_index(drop=True) for i in range(0, len(table), batch_rows)]
    frames = []
    for chunk in chunks:
        res = evaluate(chunk)
        if not isinstance(res, pd.DataFrame):
            raise SensitivityError(f"evaluate returned {type(res).__name__}, expected a DataFrame")
        if len(res) != len(chunk):
            raise SensitivityError(f"evaluate returned {len(res)} rows for {len(chunk)} inputs")
        missing = [o for o in outputs if o not in res.columns]
        if missing:
            raise SensitivityError(f"evaluate returned no column for output(s) {missing}; "
                                   f"it has {list(res.columns)}")
        frames.append(res.reset_index(drop=True))
    res = pd.concat(frames, ignore_index=True)
    status = res["status"].astype(str) if "status" in res.columns else pd.Series("ok", index=res.index)
    values = res[list(outputs)].to_numpy(dtype=float)
    finite = np.all(np.isfinite(values), axis=1)
    # a row whose status says ok but whose output is not finite is failed too, and says why
    status = status.where(finite | (status != "ok"), "nonfinite_output")
    res = res.assign(status=status.to_numpy())
    ok = status_ok(status, accept) & finite
    return res, ok


def evaluations_frame(names: Sequence[str], u: np.ndarray | None, table: pd.DataFrame,
                      res: pd.DataFrame, outputs: Sequence[str]) -> pd.DataFrame:
    """One row per design point: ``u.<factor>``, factor values, outputs, status."""
    parts = []
    if u is not None:
        parts.append(pd.DataFrame(np.asarray(u, float), columns=[f"u.{n}" for n in names]))
    parts.append(table[list(names)].reset_index(drop=True))
    parts.append(res[[c for c in outputs]].reset_index(drop=True))
    parts.append(res[["status"]].reset_index(drop=True))
    return pd.concat(parts, axis=1)


def failure_summary(res: pd.DataFrame, ok: np.ndarray) -> dict[str, int]:
    """Count of failed rows by status reason."""
    reasons: dict[str, int] = {}
    for status in res.loc[~ok, "status"].astype(str):
        for reason in status.split(";"):
            reasons[reason] = reasons.get(reason, 0) + 1
    return reasons


def failure_meta(names: Sequence[str], u: np.ndarray | None, res: pd.DataFrame, ok: np.ndarray,
                 accept: Sequence[str]) -> dict[str, Any]:
    """Failure counts, and where failures sit: each factor's mean quantile level over failed rows.

    A mean level far from 0.5 (the design's mean) points at the factor's end
    that breaks the model, e.g. 0.1 = its low end.
    """
    flagged = (res["status"].astype(str) != "ok").to_numpy()
    meta: dict[str, Any] = {"n_failed_runs": int((~ok).sum()), "failure_reasons": failure_summary(res, ok),
                            "accept": list(accept), "n_accepted_flagged": int((flagged & ok).sum())}
    if u is not None and (~ok).any():
        uu = np.asarray(u, float)[~ok]
        meta["failed_mean_quantile"] = {n: float(v) for n, v in zip(names, uu.mean(axis=0))}
    return meta


def block_mask(ok: np.ndarray, block: int) -> np.ndarray:
    """Per block of ``block`` consecutive rows: True when every row of the block is ok."""
    if ok.size % block:
        raise SensitivityError(f"{ok.size} rows do not split into blocks of {block}")
    return ok.reshape(-1, block).all(axis=1)


def check_failed_blocks(method: str, n_bad: int, n_blocks: int, n_failed_rows: int, reasons: dict,
                        max_failed_fraction: float, unit: str) -> None:
    """Raise when more than ``max_failed_fraction`` of the blocks contain a failed run."""
    if n_bad == 0:
        return
    frac = n_bad / n_blocks
    if frac > max_failed_fraction or n_bad == n_blocks:
        raise SensitivityError(
            f"{method}: {n_failed_rows} run(s) failed ({reasons}), spoiling {n_bad} of {n_blocks} {unit} "
            f"({frac:.1%}); more than max_failed_fraction = {max_failed_fraction:.1%}. The estimators "
            f"need complete {unit}, and dropping this many would condition the indices on where the "
            f"model works. Inspect the failed rows (status column; failed_mean_quantile in the meta of a "
            f"run with max_failed_fraction=1 shows which factor ends fail), narrow the spec, accept a "
            f"physical flag with finite outputs (accept=('voltage_limit',), CLI --accept voltage_limit), "
            f"or raise max_failed_fraction knowingly.")


# ---------------------------------------------------------------------------------------------
# the default evaluator: the bus model through the engine
# ---------------------------------------------------------------------------------------------

def bus_evaluator(spec, cycle, params, config=None, seed: int = 0, *,
                  fixed_mission_seed: bool = True, runner=None, on_chunk=None) -> Evaluator:
    """``evaluate(table)`` running the bus model via ``ebus_mc.engine.evaluate``.

    Sobol' and Morris need a deterministic model: identical factor rows must
    give identical outputs. The engine seeds a stochastic mission cycle by
    ``seed`` and the row's ``sample`` number, so with ``fixed_mission_seed``
    (default) every row gets ``sample = 0``: the synthesized cycle is then a
    function of the mission factors alone (one realisation of the rest of the
    mission randomness, chosen by ``seed``; rerun with other seeds to see how
    much that realisation matters). Specs without mission factors are
    unaffected. ``runner`` (``ebus_mc.distributed.open_runner``) runs each
    table's rows as chunk tasks on a Dask cluster (same results). ``on_chunk(start, rows)`` is called as
    each chunk of rows is done (a progress bar).
    """
    from ..params import as_params  # imported here with the engine: the parameters import JAX
    from ..runs import engine  # imported here: the model is heavy and only this evaluator needs it

    params = as_params(params)  # here, not at the first table

    def evaluate(table: pd.DataFrame) -> pd.DataFrame:
        table = table.reset_index(drop=True)
        if fixed_mission_seed:
            table = table.assign(sample=0)
        return engine.evaluate_on(runner, spec, table, cycle=cycle, params=params, config=config, seed=seed,
                                  on_chunk=on_chunk)

    return evaluate


__all__ = ["DEFAULT_OUTPUTS", "METHODS", "Evaluator", "SensitivityError", "SensitivityResult",
           "results_to_dict", "rank_table", "salib_problem", "design_table", "run_evaluator",
           "bus_evaluator", "jsonable"]
