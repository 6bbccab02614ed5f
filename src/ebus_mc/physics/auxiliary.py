"""Auxiliary power: the cycle's trace (or a constant) shifted by an HVAC relation in T_a.

P_aux(t) = max(scale * P_trace(t) + H(T_a) - H(T_ref), P_min) where H is the
heating/cooling demand: heating_w_per_k below the heating comfort point and
cooling_w_per_k above the cooling one. The trace is taken as measured at
T_ref (the validation run's 5 C), so at T_ref the trace is used unchanged.
"""

import jax.numpy as jnp


def hvac_power(aux, ambient_c):
    heat = aux.heating_w_per_k * jnp.maximum(aux.comfort_heating_c - ambient_c, 0.0)
    cool = aux.cooling_w_per_k * jnp.maximum(ambient_c - aux.comfort_cooling_c, 0.0)
    return heat + cool


def hvac_offset(aux, ambient_c):
    """H(T_a) - H(T_ref) (W), constant over a run."""
    return hvac_power(aux, ambient_c) - hvac_power(aux, aux.hvac_reference_temperature_c)


def aux_power(aux, base_power_w, offset_w):
    return jnp.maximum(aux.scale * base_power_w + offset_w, aux.min_power_w)
