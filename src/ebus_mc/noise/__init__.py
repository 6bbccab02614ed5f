"""Noise factors: specs (TOML), unit-cube samplers and their application to parameters.

    spec = load_spec("paper-2018")
    table = spec.ppf(sample_unit(spec.d, 4096, "sobol", seed=0))
    params, in_axes = apply_factors(load_params(), table, spec)  # leading axis n on varied leaves,
                                                                 # and the jax.vmap in_axes of them
"""

from .samplers import SAMPLERS, SamplerWarning, sample_unit
from .spec import Factor, Spec, SpecError, available_specs, load_spec

_APPLY = {"Batch", "apply_factors", "mission_cycles"}


def __getattr__(name):
    # lazy: reading and checking a spec needs no JAX; applying it to parameters does (noise.apply imports it)
    if name in _APPLY:
        from . import apply

        return getattr(apply, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Spec", "Factor", "SpecError", "load_spec", "available_specs", "sample_unit", "SAMPLERS",
           "SamplerWarning", "Batch", "apply_factors", "mission_cycles"]
