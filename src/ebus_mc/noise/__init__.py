"""Noise factors: specs (TOML), unit-cube samplers and their application to parameters.

    spec = load_spec("paper-2018")
    table = spec.ppf(sample_unit(spec.d, 4096, "sobol", seed=0))
    batched = apply_factors(load_params(), table, spec)   # leading axis n on varied leaves
    in_axes = batch_axes(batched)                          # for jax.vmap
"""

from .apply import apply_factors, batch_axes, mission_cycles
from .samplers import SAMPLERS, SamplerWarning, sample_unit
from .spec import Factor, Spec, SpecError, available_specs, load_spec

__all__ = ["Spec", "Factor", "SpecError", "load_spec", "available_specs", "sample_unit", "SAMPLERS",
           "SamplerWarning", "apply_factors", "batch_axes", "mission_cycles"]
