"""Noise factors: specs (TOML), unit-cube samplers and their application to parameters.

    spec = load_spec("paper-2018")
    table = spec.ppf(sample_unit(spec.d, 4096, "sobol", seed=0))
    params, in_axes = apply_factors(load_params(), table, spec)  # leading axis n on varied leaves,
                                                                 # and the jax.vmap in_axes of them
"""

from .samplers import SAMPLERS, SamplerWarning, sample_unit

#: Names loaded on first use, by module: checking a --sampler needs neither pandas nor scipy (spec), and
#: reading a spec needs no JAX (apply); each costs seconds to import.
_LAZY = {"Factor": "spec", "Spec": "spec", "SpecError": "spec", "available_specs": "spec", "load_spec": "spec",
         "Batch": "apply", "apply_factors": "apply", "mission_cycles": "apply"}


def __getattr__(name):
    if name in _LAZY:
        import importlib  # lazy: the whole point of this function (see _LAZY)

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Spec", "Factor", "SpecError", "load_spec", "available_specs", "sample_unit", "SAMPLERS",
           "SamplerWarning", "Batch", "apply_factors", "mission_cycles"]
