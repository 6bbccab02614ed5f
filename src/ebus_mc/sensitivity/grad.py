"""Local elasticities d(ln y)/d(ln theta) at nominal by forward-mode autodiff through the simulation.

Every selected parameter leaf theta_i is written as ``theta_i exp(s_i)``; the
model is a function of the vector ``s`` of log-scale multipliers, and one
batched call (``vmap`` of ``jax.jvp`` over the tangent basis e_1..e_k, i.e.
``jacfwd``) gives ``dy/ds_i`` at ``s = 0`` for every output at once. Dividing
by ``y`` gives the elasticity ``d ln y / d ln theta_i``: the percent change of
the output per percent change of the parameter.

Which parameters (:func:`continuous_paths`): every scalar leaf of BusParams
except

* integer counts (``battery.cells_series``, ``battery.cells_parallel``,
  ``motor.pole_pairs``): a fractional cell or pole pair is not a bus;
* leaves whose nominal value is 0 (``environment.headwind_mps``,
  ``battery.age_cycles`` in the nominal set): a relative change of 0 is 0, so
  their elasticity is 0 by construction and says nothing; they are listed in
  ``meta["skipped"]`` (their influence shows in OAT and Sobol' when a spec
  varies them);
* physical constants (``params.PHYSICAL_CONSTANTS``: gravity, the gas constant
  of air): not properties of a bus or its use, so they are not ranked beside
  what a spec can vary (pass them in ``paths`` to differentiate them anyway);
* array leaves (OCV polynomial, inverter map and its grids), unless
  ``include_arrays=True``: then the whole array is scaled by one multiplier
  (e.g. "the inverter efficiency level").

Temperatures (leaves named ``*_c``, in degC) are scaled in kelvin,
``T_K exp(s)``: a percent of an absolute temperature, not of a Celsius reading
that may be 0 or negative. Their ``derivative`` column is per kelvin.

Limits of a local derivative: it is exact for the smooth part of the model at
nominal only. Thresholds that switch a mode (regen speed/SOC/deceleration
limits, the standstill speed, the HVAC comfort points) enter through
comparisons, whose derivative is 0: autodiff reports the smooth effect and
misses the jump a finite change causes. Maxima/minima (peak power, min SOC)
differentiate at their arg-max/arg-min. The finite-difference check
(:func:`finite_difference_elasticities`) shows where that matters.
"""

from __future__ import annotations

# Lazy imports: start-up time: the model (JAX) loads only for the bus path

import time
from typing import Any, Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ..params import COUNT_FIELDS, PHYSICAL_CONSTANTS, BusParams, as_params, field_paths, get_path, replace_path
from .core import DEFAULT_OUTPUTS, SensitivityError, SensitivityResult, rank_table
import dataclasses

KELVIN_OFFSET = 273.15


def is_temperature(path: str) -> bool:
    """A degC leaf (named ``*_c``): differentiated with respect to absolute temperature."""
    return path.endswith("_c")


def continuous_paths(params: BusParams, include_arrays: bool = False) -> tuple[list[str], dict[str, str]]:
    """(paths to differentiate, {skipped path: reason}) for ``params``."""
    paths, skipped = [], {}
    for path in field_paths():
        value = np.asarray(get_path(params, path))
        if path in COUNT_FIELDS:
            skipped[path] = "integer count"
        elif path in PHYSICAL_CONSTANTS:
            skipped[path] = "physical constant: not a property of the bus or its use"
        elif value.ndim > 0 and not include_arrays:
            skipped[path] = "array leaf (include_arrays=False)"
        elif not is_temperature(path) and np.all(value == 0):
            skipped[path] = "nominal value 0: elasticity is 0 by construction"
        else:
            paths.append(path)
    return paths, skipped


def _scaled(path: str, theta, s):
    """theta exp(s), written so that s = 0 gives theta exactly (kelvin for temperatures)."""
    if is_temperature(path):
        return theta + (theta + KELVIN_OFFSET) * jnp.expm1(s)
    return theta + theta * jnp.expm1(s)


def _perturbed(params: BusParams, paths: Sequence[str], s) -> BusParams:
    p = params
    for i, path in enumerate(paths):
        p = replace_path(p, path, _scaled(path, get_path(params, path), s[i]))
    return p


def _output_vector(fn, params, paths, outputs, s, args):
    out = fn(_perturbed(params, paths, s), *args)
    missing = [o for o in outputs if o not in out]
    if missing:
        raise SensitivityError(f"grad: the model returned no output {missing}; it has {sorted(out)}")
    return jnp.stack([jnp.asarray(out[o], dtype=jnp.float32) for o in outputs])


def _resolve_paths(params, paths, include_arrays):
    if paths is None:
        return continuous_paths(params, include_arrays)
    known = set(field_paths())
    bad = [p for p in paths if p not in known]
    if bad:
        raise SensitivityError(f"grad: unknown parameter path(s) {bad}")
    return list(paths), {}


def jvp_elasticities(fn: Callable[..., Mapping[str, Any]], params: BusParams, paths: Sequence[str],
                     outputs: Sequence[str] = DEFAULT_OUTPUTS, args: tuple = ()) -> tuple[np.ndarray, np.ndarray]:
    """(y at nominal (n_out,), dy/ds (k, n_out)) from one jitted ``vmap`` of ``jvp`` over the basis."""
    k = len(paths)
    if k == 0:
        raise SensitivityError("grad: no parameters to differentiate")

    @jax.jit
    def batched(params, basis, *args):
        s0 = jnp.zeros((k,), jnp.float32)
        f = lambda s: _output_vector(fn, params, paths, outputs, s, args)
        y, dy = jax.vmap(lambda t: jax.jvp(f, (s0,), (t,)))(basis)
        return y[0], dy

    y, dy = batched(params, jnp.eye(k, dtype=jnp.float32), *args)
    return np.asarray(jax.block_until_ready(y), float), np.asarray(dy, float)


def elasticities(fn: Callable[..., Mapping[str, Any]], params: BusParams, *,
                 paths: Sequence[str] | None = None, outputs: Sequence[str] = DEFAULT_OUTPUTS,
                 include_arrays: bool = False, args: tuple = ()) -> SensitivityResult:
    """Elasticities of ``fn(params, *args) -> {output: scalar}`` at ``params`` (ranked by |value|).

    ``fn`` must be a JAX function of the parameters (the bus model:
    :func:`bus_model_fn`). ``args`` are passed through the jit as traced
    arguments (prepared cycle inputs). Table columns: ``value`` (elasticity),
    ``derivative`` (dy/dtheta in the parameter's units, per K for
    temperatures), ``parameter_value``, ``output_value``.
    """
    params = as_params(params)
    paths, skipped = _resolve_paths(params, paths, include_arrays)
    t0 = time.perf_counter()
    y, dy = jvp_elasticities(fn, params, paths, outputs, args)
    wall = time.perf_counter() - t0
    theta = [np.asarray(get_path(params, p), float) for p in paths]
    # dtheta/ds at s = 0: theta (T_K for temperatures); an array leaf has no single derivative
    scale = np.array([np.nan if th.ndim else float(th) + (KELVIN_OFFSET if is_temperature(p) else 0.0)
                      for p, th in zip(paths, theta)])
    tables = {}
    for j, out in enumerate(outputs):
        with np.errstate(divide="ignore", invalid="ignore"):
            elast = dy[:, j] / y[j]
            deriv = dy[:, j] / scale
        rows = pd.DataFrame({
            "factor": paths, "elasticity": elast, "derivative": deriv,
            "parameter_value": [float(th) if th.ndim == 0 else np.nan for th in theta],
            "output_value": y[j],
        })
        tables[out] = rank_table(rows, key="elasticity", by_abs=True)
    notes = ["forward-mode autodiff (vmap of jax.jvp over the tangent basis); thresholds "
             "(mode switches) contribute 0, see docs/sensitivity.md"]
    bad = ~np.isfinite(dy)
    if bad.any():
        notes.append(
            f"autodiff gave non-finite derivatives for {int(bad.any(axis=1).sum())} of {len(paths)} parameters "
            f"(outputs {[o for j, o in enumerate(outputs) if bad[:, j].any()]}) although the outputs are finite: "
            "typically sqrt(max(x, 0)) clamped at 0 inside the model, whose tangent is 0/0 = NaN and spreads "
            "through every later min/max/where; a sqrt with a finite derivative at 0 (jax.custom_jvp) fixes it")
    meta = {"method": "grad", "n_parameters": len(paths), "skipped": skipped, "n_nonfinite": int(bad.sum()),
            "outputs_at_nominal": {o: float(v) for o, v in zip(outputs, y)},
            "wall_s_compile_and_run": wall, "include_arrays": include_arrays,
            "definition": "d ln(output) / d ln(parameter) at nominal; temperatures in kelvin",
            "notes": notes}
    return SensitivityResult("grad", tables, meta, None)


def finite_difference_elasticities(fn: Callable[..., Mapping[str, Any]], params: BusParams,
                                   paths: Sequence[str], *, outputs: Sequence[str] = DEFAULT_OUTPUTS,
                                   h: float = 0.01, args: tuple = ()) -> pd.DataFrame:
    """Central differences in log scale, ``(y(e^h theta) - y(e^-h theta)) / (2 h y(theta))``.

    One jitted ``vmap`` over the 2k+1 perturbed parameter sets. Returns a
    DataFrame indexed by parameter path with one column per output. Choose
    ``h`` large enough that step-to-step jitter of a time-stepped model
    (threshold crossings move by whole steps) is small against ``h`` times the
    elasticity, small enough for the O(h^2) truncation error.
    """
    paths = list(paths)
    k = len(paths)
    s = np.vstack([np.zeros((1, k)), h * np.eye(k), -h * np.eye(k)]).astype(np.float32)

    @jax.jit
    def batched(params, s, *args):
        return jax.vmap(lambda si: _output_vector(fn, params, paths, outputs, si, args))(s)

    y = np.asarray(batched(params, jnp.asarray(s), *args), float)
    y0, yp, ym = y[0], y[1:k + 1], y[k + 1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        e = (yp - ym) / (2.0 * h * y0)
    return pd.DataFrame(e, index=pd.Index(paths, name="factor"), columns=list(outputs))


def check_against_finite_differences(result: SensitivityResult, fn, params: BusParams, *,
                                     output: str = "energy_per_km_kwh", top: int = 5, h: float = 0.01,
                                     args: tuple = ()) -> pd.DataFrame:
    """Autodiff vs central differences for the ``top`` parameters of ``output``.

    Returns rows ``factor, autodiff, finite_difference, rel_error``
    (|ad - fd| / |fd|).
    """
    table = result.tables[output].head(top)
    fd = finite_difference_elasticities(fn, params, list(table["factor"]), outputs=[output], h=h, args=args)
    ad = table.set_index("factor")["value"]
    out = pd.DataFrame({"autodiff": ad, "finite_difference": fd[output]})
    out["rel_error"] = (out["autodiff"] - out["finite_difference"]).abs() / out["finite_difference"].abs()
    return out.reset_index()


# ---------------------------------------------------------------------------------------------
# the bus model
# ---------------------------------------------------------------------------------------------

def bus_model_fn(cycle, config=None):
    """(fn, args) with ``fn(params, inputs) = model.simulate(params, inputs, config).scalars``."""
    from .. import model  # imported here: only the bus path needs the model

    config = model.SimConfig() if config is None else config
    if getattr(config, "trace", False):
        config = dataclasses.replace(config, trace=False)
    inputs = model.prepare_inputs(cycle, config)

    def fn(params, inputs):
        return model.simulate(params, inputs, config).scalars

    return fn, (inputs,)


def bus_elasticities(cycle, params: BusParams, config=None, *, paths: Sequence[str] | None = None,
                     outputs: Sequence[str] = DEFAULT_OUTPUTS, include_arrays: bool = False) -> SensitivityResult:
    """Elasticities of the bus model's outputs on ``cycle`` at ``params``."""
    params = as_params(params)
    fn, args = bus_model_fn(cycle, config)
    res = elasticities(fn, params, paths=paths, outputs=outputs, include_arrays=include_arrays, args=args)
    # the run the derivatives are taken at, by the status rule of every command: elasticities of a bus that
    # did not do the job (stopped at its battery's floor, fell short) describe that failure, not the bus
    from ..runs import engine  # lazy: engine pulls in the batch machinery

    nominal = {k: float(v) for k, v in fn(params, *args).items()}
    res.meta["status"] = engine.run_status(nominal, params)
    if res.meta["status"] != "ok":
        res.meta["notes"].append(f"the run at these parameters has status {res.meta['status']}, not ok: its "
                                 f"elasticities describe a run that did not do the job")
    res.meta["cycle"] = getattr(cycle, "name", str(cycle))
    res.meta["config"] = {k: getattr(config, k) for k in ("dt", "integrator")} if config is not None else "default"
    return res


__all__ = ["elasticities", "bus_elasticities", "bus_model_fn", "continuous_paths", "jvp_elasticities",
           "finite_difference_elasticities", "check_against_finite_differences", "COUNT_FIELDS"]
