"""Independent re-derivations of the model's relations for the tests (NumPy, from the parameter values).

Nothing here calls the model's physics code: a wrong formula there cannot make these agree.
"""

import math

import numpy as np

from ebus_mc.cycles.core import Cycle, flat_grade
from ebus_mc.params import get_path


def pf(p, path):
    return float(np.asarray(get_path(p, path)))


def make_cycle(t, v, name="test", grade=None, aux=None, coast=None):
    gx, g = flat_grade() if grade is None else grade
    return Cycle(name, np.asarray(t, float), np.asarray(v, float), np.asarray(gx, float), np.asarray(g, float),
                 aux_power_w=None if aux is None else np.asarray(aux, float),
                 coast=None if coast is None else np.asarray(coast, bool))


def torque_constant(p):
    return 1.5 * pf(p, "motor.pole_pairs") * pf(p, "motor.magnet_flux_vs")


def inverter_efficiency(p, torque, omega):
    """eta = P_el / (P_el + P0 + a I + b I^2 + c / omega) at the clipped operating point, I = T / k_t,
    P_el = T omega + 3/2 R_s I^2 (nominal.toml's loss model)."""
    t = np.clip(np.abs(torque), pf(p, "inverter.torque_min_nm"), pf(p, "inverter.torque_max_nm"))
    w = np.clip(np.abs(omega), pf(p, "inverter.speed_min_rad_s"), pf(p, "inverter.speed_max_rad_s"))
    i = t / torque_constant(p)
    p_el = t * w + 1.5 * pf(p, "motor.stator_resistance_ohm") * i * i
    loss = (pf(p, "inverter.loss_constant_w") + pf(p, "inverter.loss_linear_w_per_a") * i
            + pf(p, "inverter.loss_quadratic_ohm") * i * i + pf(p, "inverter.loss_speed_w_rad_s") / w)
    return p_el / (p_el + loss)


def air_density(p):
    return pf(p, "environment.air_pressure_pa") / (pf(p, "environment.air_gas_constant")
                                                  * (pf(p, "environment.ambient_temperature_c") + 273.15))


def gear(p):
    return pf(p, "vehicle.gear_ratio") / pf(p, "vehicle.tyre_radius_m")


def equivalent_mass(p):
    return pf(p, "vehicle.mass_kg") + pf(p, "vehicle.inertia_kgm2") * gear(p) ** 2


def ocv_pack(p, soc):
    c = np.asarray(p.battery.ocv_coefficients, float)
    return pf(p, "battery.cells_series") * np.polyval(c[::-1], 1.0 - soc)


def pack_resistance(p):
    r = pf(p, "battery.cell_resistance_ohm") * math.exp(pf(p, "battery.resistance_temperature_coefficient") * (
        pf(p, "battery.resistance_reference_temperature_c") - pf(p, "battery.temperature_c")))
    return r * pf(p, "battery.cells_series") / pf(p, "battery.cells_parallel")


def charge_limit(p, ocv, u_b):
    """BMS charge-current limit (A): x2 I_cell, derated linearly between the onset and zero overvoltages."""
    over = u_b / ocv - 1.0
    f1, f0 = pf(p, "battery.charge_derate_onset_fraction"), pf(p, "battery.charge_derate_zero_fraction")
    return pf(p, "battery.cells_parallel") * pf(p, "battery.cell_max_charge_current_a") * np.clip(
        (f0 - over) / (f0 - f1), 0.0, 1.0)
