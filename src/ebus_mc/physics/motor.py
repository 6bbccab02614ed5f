"""Permanent-magnet synchronous motor in the rotor dq frame, eqs 13-17.

u_s = R_s i_s + d psi_s/dt + j omega_s psi_s      (13)
psi_s = L_s i_s + psi_f                            (14)  (surface PMSM, L_d = L_q = L_s)
T_M = 3/2 p Im{i_s conj(psi_s)} = 3/2 p psi_f i_q   (15)
omega_s = p omega_r                                (17)
The drivetrain is rigid, so eq 16's omega_r is tied to the bus speed
(omega_r = v i / r_t) and J_t enters the equivalent mass (road.equivalent_mass).
Amplitude-invariant dq: electrical power is 3/2 (u_d i_d + u_q i_q).
"""

import dataclasses

import jax.numpy as jnp

from .mathops import safe_sqrt


def parallel_equivalent(motor):
    """One motor equivalent to ``motor.count`` identical motors on one DC link and one shaft speed,
    sharing the torque equally (each with its own inverter and controller).

    Per motor u = R i + L di/dt + j w (L i + psi_f); the equivalent carries the summed current
    I = n i, so u = (R/n) I + (L/n) dI/dt + j w ((L/n) I + psi_f): the same flux linkage and voltage,
    R/n and L/n, and n times the torque, power and current limits. Torque (3/2 p psi_f I_q), copper
    loss (3/2 (R/n) I^2) and magnetic energy are then the sums over the motors exactly. count = 1
    returns the same values.
    """
    n = motor.count
    return dataclasses.replace(motor, inductance_h=motor.inductance_h / n,
                               stator_resistance_ohm=motor.stator_resistance_ohm / n,
                               max_torque_nm=motor.max_torque_nm * n, max_power_w=motor.max_power_w * n,
                               max_current_a=motor.max_current_a * n,
                               max_current_regen_a=motor.max_current_regen_a * n, count=motor.count / n)


def torque_constant(motor):
    """k_t = 3/2 p psi_f (N m / A)."""
    return 1.5 * motor.pole_pairs * motor.magnet_flux_vs


def current_derivatives(motor, i_d, i_q, u_d, u_q, omega_e):
    """Eqs 13-14 solved for di/dt (A/s)."""
    L = motor.inductance_h
    did = (u_d - motor.stator_resistance_ohm * i_d + omega_e * L * i_q) / L
    diq = (u_q - motor.stator_resistance_ohm * i_q - omega_e * (L * i_d + motor.magnet_flux_vs)) / L
    return did, diq


def torque_limit(motor, omega_r, regenerating=False):
    """Available shaft torque magnitude: the least of the torque, phase-current and power limits (N m).

    The phase-current cap is the motoring one, or the regenerating one when ``regenerating``.
    """
    i_max = motor.max_current_regen_a if regenerating else motor.max_current_a
    return jnp.minimum(jnp.minimum(motor.max_torque_nm, torque_constant(motor) * i_max),
                       motor.max_power_w / jnp.maximum(omega_r, 1e-3))


def current_references(motor, torque_ref, omega_e, max_phase_v):
    """(i_d*, i_q*) for a torque request: i_d = 0 below base speed, field weakening above.

    Field weakening keeps the flux linkage within psi_max = margin * u_max / omega_s:
    (psi_f + L i_d)^2 + (L i_q)^2 <= psi_max^2, with |i_s| <= I_max (the motoring cap, or the
    regenerating one for a braking torque). The request is first clipped to the torque-speed envelope:
    below base speed the current circle alone (i_q <= I_max); above it the intersection of the current
    and voltage circles, i_d = (psi_max^2 - psi_f^2 - L^2 I_max^2) / (2 psi_f L), held at -psi_f / L
    (full flux cancellation) beyond. Then i_d is the least field weakening that fits that i_q.
    """
    L, psi_f = motor.inductance_h, motor.magnet_flux_vs
    i_max = jnp.where(torque_ref < 0.0, motor.max_current_regen_a, motor.max_current_a)
    psi_max = motor.field_weakening_margin * max_phase_v / jnp.maximum(jnp.abs(omega_e), 1.0)
    id_floor = -jnp.minimum(i_max, psi_f / L)
    # the envelope at this speed: the largest i_q either circle allows
    id_env = jnp.clip((psi_max * psi_max - psi_f * psi_f - (L * i_max) ** 2) / (2.0 * psi_f * L), id_floor, 0.0)
    iq_max = jnp.minimum(safe_sqrt(i_max * i_max - id_env * id_env),
                         safe_sqrt(psi_max * psi_max - (psi_f + L * id_env) ** 2) / L)
    i_q = jnp.clip(torque_ref / torque_constant(motor), -iq_max, iq_max)
    flux_room = safe_sqrt(psi_max * psi_max - (L * i_q) ** 2)
    i_d = jnp.clip((flux_room - psi_f) / L, id_floor, 0.0)
    return i_d, i_q


def copper_loss(motor, i_d, i_q):
    """3/2 R_s |i_s|^2 (W)."""
    return 1.5 * motor.stator_resistance_ohm * (i_d * i_d + i_q * i_q)


def magnetic_energy(motor, i_d, i_q):
    """3/2 * 1/2 L |i_s|^2 (J), stored in the winding inductance."""
    return 0.75 * motor.inductance_h * (i_d * i_d + i_q * i_q)
