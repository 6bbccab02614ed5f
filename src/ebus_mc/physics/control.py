"""Virtual driver and cascaded controllers.

Speed loop (the driver): wheel-force demand = feed-forward of the commanded
acceleration and the road loads at the commanded speed + PI on the speed
error, then a first-order lag with a rate limiter. Current loop: dq PI with
pole-zero cancellation (K_p = L w_c, K_i = R_s w_c), cross-coupling
decoupling, and voltage saturation |u_s| <= u_max with conditional
integration (anti-windup).
"""

import jax.numpy as jnp

from .mathops import safe_sqrt


def speed_gains(control, equivalent_mass):
    kp = equivalent_mass * control.speed_bandwidth_rad_s
    return kp, kp * control.speed_integral_rad_s


def current_gains(control, motor):
    wc = control.current_bandwidth_rad_s
    return motor.inductance_h * wc, motor.stator_resistance_ohm * wc


def force_filter_derivative(control, force_demand, force_state):
    """Rate-limited first-order lag of the force demand (N/s)."""
    rate = (force_demand - force_state) / control.force_time_constant_s
    return jnp.clip(rate, -control.force_rate_limit_n_per_s, control.force_rate_limit_n_per_s)


def saturate_voltage(u_d, u_q, u_max):
    """Scale (u_d, u_q) onto the circle |u| <= u_max; returns (u_d, u_q, saturated)."""
    mag = safe_sqrt(u_d * u_d + u_q * u_q)
    saturated = mag > u_max
    scale = jnp.where(saturated, u_max / jnp.maximum(mag, 1e-9), 1.0)
    return u_d * scale, u_q * scale, saturated


def current_pi_voltages(kp, xi_d, xi_q, e_d, e_q, omega_e, inductance, flux, i_d, i_q):
    """dq voltage commands with cross-coupling decoupling (V)."""
    u_d = kp * e_d + xi_d - omega_e * inductance * i_q
    u_q = kp * e_q + xi_q + omega_e * (inductance * i_d + flux)
    return u_d, u_q
