"""Braking modes of Table 1 and the regenerative / mechanical split.

Assisted regeneration only while SOC < 90 % and the demanded deceleration < 4 m/s2, and with
speed: off below 4 km/h, blended in linearly up to full at 5 km/h (the authors' model,
paper-model-facts.md); otherwise the mechanical brakes alone. In assisted regeneration the motor
brakes within its torque, phase-current and power limits and the battery's (BMS-derated)
charge-current limit, and the friction brakes supply the rest.
"""

import jax.numpy as jnp


def regen_blend(braking, soc, speed_mps, decel_demand_mps2):
    """Share of the braking demand the motor may take (0..1): Table 1's conditions times the speed blend."""
    allowed = (soc < braking.regen_max_soc) & (decel_demand_mps2 < braking.regen_max_decel_mps2)
    ramp = (speed_mps - braking.regen_min_speed_mps) / (braking.regen_full_speed_mps - braking.regen_min_speed_mps)
    return jnp.where(allowed, jnp.clip(ramp, 0.0, 1.0), 0.0)


def split_force_demand(force_n, gear, gear_efficiency, torque_limit_nm, regen_torque_limit_nm, blend):
    """Split a wheel-force demand into a motor torque reference and a friction-brake force.

    gear = i / r_t (1/m). Motoring: T = F / (gear eta_g), capped by the motor.
    Braking: T = blend x F eta_g / gear (negative), capped by the regen limit (blend 0: no
    regeneration); the brake force (>= 0, opposing motion) is the remainder F_motor - F.
    """
    motoring_torque = jnp.minimum(force_n / (gear * gear_efficiency), torque_limit_nm)
    regen_torque = blend * jnp.maximum(force_n * gear_efficiency / gear, -regen_torque_limit_nm)
    torque_ref = jnp.where(force_n >= 0.0, motoring_torque, regen_torque)
    brake_force = jnp.where(force_n >= 0.0, 0.0, jnp.maximum(regen_torque * gear / gear_efficiency - force_n, 0.0))
    return torque_ref, brake_force


def wheel_force(torque_nm, gear, gear_efficiency):
    """Wheel force from shaft torque through the gear (losses oppose the power flow)."""
    return jnp.where(torque_nm >= 0.0, torque_nm * gear * gear_efficiency, torque_nm * gear / gear_efficiency)
