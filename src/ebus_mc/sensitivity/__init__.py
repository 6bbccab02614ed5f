"""Sensitivity ranking of the noise factors: Sobol', Morris, OAT tornado, correlations, elasticities.

Every design-based method runs one path: unit-cube design ``u`` (n, d) ->
``problem.ppf(u)`` -> factor table -> ``evaluate(table)`` -> outputs (with a
``status`` column). ``problem`` is a noise Spec (or anything with
``factor_names`` and ``ppf``), ``evaluate`` the bus model through the engine
by default (:func:`bus_evaluator`) or any injected callable, which is how the
tests check the same code on functions with known indices. See
docs/sensitivity.md for what each index means and how to read it.

>>> from ebus_mc.sensitivity import sobol_indices, bus_evaluator
>>> res = sobol_indices(spec, bus_evaluator(spec, cycle, params), n=512)  # doctest: +SKIP
>>> res.tables["energy_per_km_kwh"]                                    # doctest: +SKIP
"""

from .compare import compare_rankings, factor_targets
from .core import (DEFAULT_OUTPUTS, METHODS, SensitivityError, SensitivityResult, bus_evaluator, design_table,
                   results_to_dict, run_evaluator, salib_problem)
from .corr import correlation_ranking, load_sweep_samples, sweep_factor_columns
from .grad import (bus_elasticities, bus_model_fn, check_against_finite_differences, continuous_paths,
                   elasticities, finite_difference_elasticities)
from .morris import morris_design, morris_screening
from .oat import oat_rows, oat_tornado
from .runner import print_results, run_methods, save_results
from .sobol import sobol_design, sobol_indices

__all__ = [
    "DEFAULT_OUTPUTS", "METHODS", "SensitivityError", "SensitivityResult", "bus_evaluator", "design_table",
    "results_to_dict", "run_evaluator", "salib_problem",
    "sobol_indices", "sobol_design", "morris_screening", "morris_design", "oat_tornado", "oat_rows",
    "correlation_ranking", "load_sweep_samples", "sweep_factor_columns",
    "elasticities", "bus_elasticities", "bus_model_fn", "continuous_paths", "finite_difference_elasticities",
    "check_against_finite_differences", "compare_rankings", "factor_targets",
    "run_methods", "save_results", "print_results",
]
