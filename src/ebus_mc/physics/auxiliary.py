"""Auxiliary power: base load plus the electric part of HVAC, shifted from the trace's temperature.

Electric HVAC power at ambient T (W):
    H(T) = s_el Q_heat max(T_heat - T, 0) / COP_heat + Q_cool max(T - T_cool, 0) / COP_cool
with Q_heat, Q_cool the cabin's heat demand per kelvin (thermal), s_el the share of the heat
supplied electrically (1: electric heating, resistive COP_heat = 1 or a heat pump; 0: a
fuel-fired heater, no electric heating load) and COP_cool the air conditioning's.

The cycle's trace (or ``constant_power_w`` as a flat trace) was measured at T_ref, so it already
holds H(T_ref): at ambient T_a
    P_aux(t) = max(scale P_trace(t) + H(T_a) - H(T_ref), scale min(P_trace(t), P_base))
At T_ref this is the trace itself. Taking heating or cooling away (T_a nearer the comfort band
than T_ref) never takes the power below the base load P_base (compressor, steering, 24 V, fans),
nor below the trace where the trace itself was lower (e.g. with the compressor off).
"""

import jax.numpy as jnp


def hvac_power(aux, ambient_c):
    """H(T): electric heating plus cooling power at an ambient temperature (W)."""
    heat = aux.heating_w_per_k * jnp.maximum(aux.comfort_heating_c - ambient_c, 0.0)
    cool = aux.cooling_w_per_k * jnp.maximum(ambient_c - aux.comfort_cooling_c, 0.0)
    return aux.heating_electric_share * heat / aux.heating_cop + cool / aux.cooling_cop


def hvac_offset(aux, ambient_c):
    """H(T_a) - H(T_ref) (W), constant over a run."""
    return hvac_power(aux, ambient_c) - hvac_power(aux, aux.hvac_reference_temperature_c)


def aux_power(aux, trace_power_w, offset_w):
    """Auxiliary power (W) from the trace (or constant) measured at T_ref and the HVAC offset."""
    scaled = aux.scale * trace_power_w
    return jnp.maximum(scaled + offset_w, jnp.minimum(scaled, aux.scale * aux.base_power_w))
