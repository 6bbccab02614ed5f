"""The full dynamic bus model: one pure step, scanned over a cycle.

``simulate(params, inputs, config)`` runs ONE sample. The cycle is resampled
to the time step outside jit (``prepare_inputs``) and cut into blocks of
``trace_dt``; an outer ``lax.scan`` runs over blocks, an inner one over the
steps of a block. Energy integrals, distance and charge are summed per block
and only then added to the run totals, which keeps float32 accumulation
accurate over millions of steps (shared/PERFORMANCE.md). Traces, when asked
for, are one row per block.

Two integrators share the same physics (``_driver``, ``_road_accel``, ``_electrical_power``,
``_battery_powers``):

* ``rk4``: classic 4th-order Runge-Kutta on every state (the paper's solver;
  the reference at dt = 1 ms). Explicit, so the stiff current loop
  (~1/1257 s) and the battery RC (5 ms) limit it to dt <~ 2 ms.
* ``semi-implicit`` (default): the dq currents and their PI integrators are
  advanced by backward Euler, solved in closed form (the decoupled loop is a
  pair of 2x2 linear systems, or one rotation system when the voltage
  saturates); the battery RC state by its exact exponential solution; the
  slow mechanical and controller states by explicit (symplectic) Euler using
  the new motor torque. Stable at any step; the default 20 ms is as close to
  RK4 at 1 ms as 10 ms is (docs/model.md, step study).

Discrete decisions (braking mode, standstill hold) and the voltage limit
(from the previous step's terminal voltage, breaking the algebraic loop as a
unit delay would) are held over a step.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from . import DEFAULT_DT, warn_if_slow_loops
from .cycles.core import Cycle
from .params import BusParams, float_dtype, load_params
from .physics import auxiliary, battery, braking, control, inverter, motor, road
from .physics.mathops import safe_sqrt

INTEGRATORS = ("semi-implicit", "rk4")

SCALAR_OUTPUTS = [
    "energy_per_km_kwh", "distance_km", "duration_s", "battery_energy_out_kwh", "regen_energy_kwh",
    "net_battery_energy_kwh", "aux_energy_kwh", "loss_rolling_kwh", "loss_aero_kwh", "grade_energy_kwh",
    "loss_copper_kwh", "loss_inverter_kwh", "loss_gear_kwh", "loss_battery_kwh", "loss_brake_kwh",
    "peak_power_kw", "peak_regen_power_kw", "min_soc", "final_soc", "min_voltage_v", "speed_rmse_kmh",
    "energy_balance_residual",
]

TRACE_COLUMNS = [
    "time_s", "speed_kmh", "speed_cmd_kmh", "position_m", "elevation_m", "battery_power_kw",
    "battery_current_a", "battery_voltage_v", "soc", "motor_torque_nm", "motor_speed_rpm", "aux_power_kw",
]

J_PER_KWH = 3.6e6
DERATE_EFFICIENCY = 0.9  # motor + inverter efficiency assumed by the BMS power derating (nominal.toml)


def _barrier(x):
    """Keeps the inverter map's value intact until fusion (``inverter.efficiency`` marks it "compute
    once" with a normalising division, which the simplifier could otherwise fold into its consumers).
    Measured: 823 fused operations a step per sample with it, 1,024 without. (A barrier elsewhere
    changed nothing; ``_once`` is what materialises a value.)"""
    return jax.lax.optimization_barrier(x)


def _once(pl, *xs):
    """``x / 1``: exact (IEEE), but a division, which XLA's fusion counts as expensive. XLA then stores x
    once and every consumer reads it, instead of recomputing x's whole expression inside each fused
    consumer (free when it is a few ops, not when x is the PI voltage or the current reference).
    ``pl.one`` is a runtime 1.0 so the compiler cannot fold the division away."""
    out = tuple(x / pl.one for x in xs)
    return out if len(out) > 1 else out[0]


def _f(x):
    return jnp.asarray(x, dtype=float_dtype())


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static settings of a run (hashable: a change recompiles)."""

    dt: float = DEFAULT_DT
    integrator: str = "semi-implicit"
    trace_dt: float = 1.0
    trace: bool = False

    def __post_init__(self):
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; expected one of {INTEGRATORS}")
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        if self.trace_dt < self.dt:
            raise ValueError(f"trace_dt ({self.trace_dt}) must be >= dt ({self.dt})")

    @property
    def steps_per_block(self) -> int:
        return max(int(round(self.trace_dt / self.dt)), 1)


class ModelInputs(NamedTuple):
    """A cycle on the step grid: per-step arrays of shape (blocks, steps_per_block)."""

    speed_cmd: Any      # m/s at the start of each step
    accel_cmd: Any      # m/s2 over the step (the command is piecewise linear)
    aux_base_w: Any     # auxiliary power before scale and HVAC offset (trace or constant)
    active: Any         # 1 inside the cycle, 0 in padding
    grade: Any          # (m,) grade on a uniform distance grid
    elevation: Any      # (m,) elevation on the same grid
    grade_dx: Any       # grid spacing (m)
    initial_speed: Any  # m/s, the cycle's first speed (0 for a cycle from standstill)


class State(NamedTuple):
    speed: Any          # bus speed v (m/s), >= 0
    force_cmd: Any      # filtered wheel-force demand (N)
    xi_speed: Any       # speed PI integrator (N)
    i_d: Any            # dq currents (A)
    i_q: Any
    xi_d: Any           # current PI integrators (V)
    xi_q: Any
    u_tau: Any          # battery RC voltage (V)
    u_b: Any            # terminal voltage of the last step (V), sets the voltage limit
    accel: Any          # acceleration of the last step (m/s2), predictor for the motor speed
    position: Any       # distance travelled (m)
    charge: Any         # charge drawn from the pack (C)


SLOW = ("speed", "force_cmd", "xi_speed", "xi_d", "xi_q", "position", "charge")

ENERGIES = ("chem", "terminal", "batt_out", "batt_in", "aux", "inverter", "copper", "gear", "rolling", "aero",
            "grade", "brake", "battery_loss", "sq_err", "time")
#: The integrals summed step by step; the others are an exact per-block count (time: a sum of 0/1 flags,
#: exact in any order) or follow from them (terminal = batt_out - batt_in), which keeps them out of the
#: per-step work. Auxiliary energy stays a step-by-step sum: a block reduction is compiled differently for
#: different batch shapes (a 4096-sample shard summed in another order, 3e-7 apart).
STEP_ENERGIES = tuple(k for k in ENERGIES if k not in ("terminal", "time"))


class Plant(NamedTuple):
    """Per-sample constants derived once from the parameters (outside the scan)."""

    m_eq: Any
    gear: Any
    aero_k: Any
    r_ss: Any
    r_tau: Any
    c_tau: Any
    tau: Any
    capacity_c: Any
    kp_v: Any
    ki_v: Any
    kp_i: Any
    ki_i: Any
    kt: Any
    hvac_offset_w: Any
    charge_limit_a: Any
    inverter: Any       # inverter.Table
    rc_decay: Any       # exp(-dt / tau), filled in by simulate
    one: Any            # exactly 1.0, a runtime value (see ``_once``), filled in by simulate


def make_plant(p: BusParams) -> Plant:
    v, b, m = p.vehicle, p.battery, p.motor
    m_eq = road.equivalent_mass(v)
    rho = road.air_density(p.environment.ambient_temperature_c, p.environment.air_pressure_pa,
                           p.environment.air_gas_constant)
    r_ss, r_tau, c_tau, capacity_c = battery.pack_constants(b)
    kp_v, ki_v = control.speed_gains(p.control, m_eq)
    kp_i, ki_i = control.current_gains(p.control, m)
    return Plant(
        m_eq=m_eq, gear=v.gear_ratio / v.tyre_radius_m, aero_k=0.5 * v.drag_coefficient * rho * v.frontal_area_m2,
        r_ss=r_ss, r_tau=r_tau, c_tau=c_tau, tau=r_tau * c_tau, capacity_c=capacity_c, kp_v=kp_v, ki_v=ki_v,
        kp_i=kp_i, ki_i=ki_i, kt=motor.torque_constant(m),
        hvac_offset_w=auxiliary.hvac_offset(p.auxiliary, p.environment.ambient_temperature_c),
        charge_limit_a=b.max_charge_current_a, inverter=inverter.prepare(p.inverter), rc_decay=None, one=None,
    )


# ----------------------------------------------------------------------------------------------
# inputs
# ----------------------------------------------------------------------------------------------

def prepare_inputs(cycle: Cycle, config: SimConfig, n_steps: int | None = None) -> ModelInputs:
    """Resample a cycle onto the step grid (explicit linear interpolation) and block it.

    ``n_steps`` pads (standstill, inactive) to a common length so cycles of a
    batch share one grid.
    """
    dt, spb = config.dt, config.steps_per_block
    n_cycle = int(math.floor(cycle.duration_s / dt + 1e-9))
    n = n_cycle if n_steps is None else int(n_steps)
    if n < n_cycle:
        raise ValueError(f"n_steps={n} is shorter than cycle {cycle.name!r} ({n_cycle} steps)")
    n_blocks = -(-n // spb)
    total = n_blocks * spb
    t = cycle.time_s[0] + dt * np.arange(total + 1)
    speed = np.interp(t, cycle.time_s, cycle.speed_mps)  # held at its last value past the end
    accel = np.diff(speed) / dt
    speed = speed[:-1]
    inside = np.arange(total) < n_cycle
    speed = np.where(inside, speed, 0.0)  # padding: standstill, inactive
    accel = np.where(inside, accel, 0.0)
    if cycle.coast is not None:  # coasting: command -1 m/s is the model's "no driver" marker
        coast = np.interp(t[:-1], cycle.time_s, np.asarray(cycle.coast, float)) > 0.5
        speed = np.where(coast, -1.0, speed)
        accel = np.where(coast, 0.0, accel)
    active = inside.astype(np.float32)
    if cycle.aux_power_w is not None:
        aux = np.interp(t[:-1], cycle.time_s, cycle.aux_power_w)
    else:
        aux = np.full(total, np.nan)  # NaN = "use the parameter constant" (resolved in simulate)
    aux = np.where(active > 0, aux, 0.0)
    grade, elevation, dx = grade_table(cycle)
    shape = (n_blocks, spb)
    f32 = lambda a: jnp.asarray(np.asarray(a), dtype=float_dtype())
    return ModelInputs(speed_cmd=f32(speed.reshape(shape)), accel_cmd=f32(accel.reshape(shape)),
                       aux_base_w=f32(aux.reshape(shape)), active=f32(active.reshape(shape)),
                       grade=f32(grade), elevation=f32(elevation), grade_dx=f32(dx),
                       initial_speed=f32(float(cycle.speed_mps[0])))


def grade_table(cycle: Cycle, max_points: int = 20000, fixed_dx: float | None = None, n_points: int | None = None):
    """Grade and elevation on a uniform distance grid covering the route plus 20 % margin.

    ``fixed_dx``/``n_points`` force a grid, so the cycles of a batch share one shape.
    """
    x, g = np.asarray(cycle.grade_distance_m, float), np.asarray(cycle.grade, float)
    if fixed_dx is None:
        length = max(float(x[-1]), cycle.distance_m, 1.0) * 1.2 + 10.0
        dx = max(1.0, length / max_points)
        grid = np.arange(0.0, length + dx, dx)
    else:
        dx = float(fixed_dx)
        grid = dx * np.arange(int(n_points))
    gg = np.interp(grid, x, g)
    elev = np.concatenate([[0.0], np.cumsum(0.5 * (gg[1:] + gg[:-1]) * dx)])
    return gg, elev, dx


def _lookup(table, dx, position):
    """Linear interpolation on a uniform grid (held at the ends)."""
    idx = jnp.clip(position / dx, 0.0, table.shape[0] - 1.001)
    i0 = jnp.floor(idx).astype(jnp.int32)
    w = idx - i0
    return table[i0] * (1.0 - w) + table[i0 + 1] * w


# ----------------------------------------------------------------------------------------------
# the physics of one instant
# ----------------------------------------------------------------------------------------------

class Held(NamedTuple):
    """Values held over one step."""

    speed_cmd: Any
    accel_cmd: Any
    aux_w: Any
    active: Any
    regen_ok: Any
    hold: Any
    u_b: Any            # terminal voltage of the last step (V)
    u_max: Any          # phase-voltage limit from it
    p_batt_max: Any     # BMS discharge-power limit (terminal voltage >= derating voltage)
    ocv_pack: Any       # open-circuit voltage at the step's start SOC
    grade: Any
    sin_t: Any
    cos_t: Any


def _block_inputs(p: BusParams, pl: Plant, v_cmd, a_cmd, aux_base, active):
    """What the inputs of one block give without the state, computed for the whole block at once."""
    aux_base = jnp.where(jnp.isnan(aux_base), p.auxiliary.constant_power_w, aux_base)
    aux_w = auxiliary.aux_power(p.auxiliary, aux_base, pl.hvac_offset_w) * active
    stop_cmd = (v_cmd == 0.0) & (a_cmd <= 0.0)  # commanded standstill (the hold also needs a stopped bus)
    return aux_w, stop_cmd


def _hold_values(p: BusParams, pl: Plant, s: State, x, inputs: ModelInputs):
    v_cmd, a_cmd, aux_w, active, stop_cmd, pos_total, soc = x
    regen_ok = braking.regen_allowed(p.braking, soc, s.speed, jnp.maximum(-a_cmd, 0.0))
    hold = stop_cmd & (s.speed < p.control.standstill_speed_mps)
    grade = _lookup(inputs.grade, inputs.grade_dx, pos_total)
    sin_t, cos_t = road.grade_trig(grade)
    u_max = p.motor.voltage_utilisation * s.u_b
    ocv_pack = p.battery.cells_series * battery.ocv_cell(p.battery.ocv_coefficients, soc)
    u_derate = p.battery.cells_series * p.battery.derate_cell_voltage_v
    p_batt_max = u_derate * jnp.maximum(ocv_pack - s.u_tau - u_derate, 0.0) / pl.r_ss
    return Held(v_cmd, a_cmd, aux_w, active, regen_ok, hold, s.u_b, u_max, p_batt_max, ocv_pack, grade, sin_t,
                cos_t)


def _driver(p: BusParams, pl: Plant, h: Held, speed, force_cmd, xi_speed, tau):
    """Speed loop: force demand, its filtered rate, and the motor/brake split."""
    veh = p.vehicle
    v_cmd = h.speed_cmd + h.accel_cmd * tau
    moving_cmd = v_cmd > 0.0
    coast = h.speed_cmd < 0.0
    ff = (pl.m_eq * h.accel_cmd
          + road.rolling_force(veh.rolling_resistance, veh.mass_kg, veh.gravity_mps2, h.cos_t, moving_cmd)
          + road.aero_force(pl.aero_k, v_cmd, p.environment.headwind_mps)
          + road.grade_force(veh.mass_kg, veh.gravity_mps2, h.sin_t))
    error = jnp.where(coast, 0.0, v_cmd - speed)
    demand = jnp.where(h.hold | coast, 0.0, ff + pl.kp_v * error + xi_speed)
    dforce = control.force_filter_derivative(p.control, demand, force_cmd)
    omega_r = speed * pl.gear
    t_lim = jnp.minimum(motor.torque_limit(p.motor, omega_r),
                        DERATE_EFFICIENCY * jnp.maximum(h.p_batt_max - h.aux_w, 0.0) / jnp.maximum(omega_r, 1e-3))
    regen_power = pl.charge_limit_a * jnp.maximum(h.u_b, 1.0) + h.aux_w
    t_regen = jnp.minimum(p.motor.max_torque_nm, regen_power / jnp.maximum(omega_r, 1e-3))
    torque_ref, brake_force = braking.split_force_demand(force_cmd, pl.gear, veh.gear_efficiency, t_lim, t_regen,
                                                         h.regen_ok)
    at_limit = (force_cmd > 0.0) & (force_cmd / (pl.gear * veh.gear_efficiency) >= t_lim) & (error > 0.0)
    dxi = jnp.where(h.hold | at_limit | coast, 0.0, pl.ki_v * error)
    return torque_ref, brake_force, dforce, dxi, error


def _road_accel(p: BusParams, pl: Plant, h: Held, speed, torque, brake_force):
    """Net force terms (N) and acceleration at speed v with shaft torque T."""
    veh = p.vehicle
    moving = speed > 0.0
    f_motor = braking.wheel_force(torque, pl.gear, veh.gear_efficiency)
    f_roll = road.rolling_force(veh.rolling_resistance, veh.mass_kg, veh.gravity_mps2, h.cos_t, moving)
    f_aero = road.aero_force(pl.aero_k, speed, p.environment.headwind_mps)
    f_grade = road.grade_force(veh.mass_kg, veh.gravity_mps2, h.sin_t)
    f_brake = jnp.where(moving, brake_force, 0.0)
    accel = (f_motor - f_roll - f_aero - f_grade - f_brake) / pl.m_eq
    return accel, f_motor, f_roll, f_aero, f_grade, f_brake


def _electrical_power(p: BusParams, pl: Plant, torque, omega_r, u_d, u_q, i_d, i_q, aux_w):
    """AC power into the motor, DC power, and battery terminal power (W)."""
    p_ac = 1.5 * (u_d * i_d + u_q * i_q)
    eta = _barrier(inverter.efficiency(pl.inverter, torque, omega_r))
    p_dc = inverter.dc_power(p_ac, eta)
    return p_ac, p_dc, p_dc + aux_w


def _battery_powers(p: BusParams, pl: Plant, soc, u_tau, p_term, ocv_pack=None):
    if ocv_pack is None:
        ocv_pack = p.battery.cells_series * battery.ocv_cell(p.battery.ocv_coefficients, soc)
    source = ocv_pack - u_tau
    i_b, feasible = battery.current_for_power(source, pl.r_ss, p_term)
    u_b = source - pl.r_ss * i_b
    return i_b, u_b, ocv_pack, feasible


# ----------------------------------------------------------------------------------------------
# integrators
# ----------------------------------------------------------------------------------------------

def _powers_dict(**kw):
    return {k: kw[k] for k in ENERGIES}


def _rk4_derivative(p, pl, h: Held, y, tau, soc0_charge):
    """Time derivatives of every state and the instantaneous powers (for RK4)."""
    (speed, force_cmd, xi_speed, i_d, i_q, xi_d, xi_q, u_tau, dpos, dq) = y
    torque_ref, brake_force, dforce, dxi_speed, error = _driver(p, pl, h, speed, force_cmd, xi_speed, tau)
    omega_r = speed * pl.gear
    omega_e = p.motor.pole_pairs * omega_r
    id_ref, iq_ref = _once(pl, *motor.current_references(p.motor, torque_ref, omega_e, h.u_max))
    u_d, u_q = control.current_pi_voltages(pl.kp_i, xi_d, xi_q, id_ref - i_d, iq_ref - i_q, omega_e,
                                           p.motor.inductance_h, p.motor.magnet_flux_vs, i_d, i_q)
    u_d, u_q, sat = control.saturate_voltage(*_once(pl, u_d, u_q), h.u_max)
    u_d, u_q = _once(pl, u_d, u_q)
    did, diq = motor.current_derivatives(p.motor, i_d, i_q, u_d, u_q, omega_e)
    dxi_d = jnp.where(sat, 0.0, pl.ki_i * (id_ref - i_d))
    dxi_q = jnp.where(sat, 0.0, pl.ki_i * (iq_ref - i_q))
    torque = pl.kt * i_q
    accel, f_motor, f_roll, f_aero, f_grade, f_brake = _road_accel(p, pl, h, speed, torque, brake_force)
    p_ac, p_dc, p_term = _electrical_power(p, pl, torque, omega_r, u_d, u_q, i_d, i_q, h.aux_w)
    soc = soc0_charge(dq)
    i_b, u_b, ocv_pack, feasible = _battery_powers(p, pl, soc, u_tau, p_term)
    du_tau = battery.rc_derivative(u_tau, i_b, pl.r_tau, pl.c_tau)
    a = h.active
    powers = _powers_dict(
        chem=ocv_pack * i_b * a, terminal=p_term * a, batt_out=jnp.maximum(p_term, 0.0) * a,
        batt_in=jnp.maximum(-p_term, 0.0) * a, aux=h.aux_w, inverter=(p_dc - p_ac) * a,
        copper=motor.copper_loss(p.motor, i_d, i_q) * a, gear=(torque * omega_r - f_motor * speed) * a,
        rolling=f_roll * speed * a, aero=f_aero * speed * a, grade=f_grade * speed * a, brake=f_brake * speed * a,
        battery_loss=(pl.r_ss * i_b * i_b + u_tau * u_tau / pl.r_tau) * a, sq_err=error * error * a, time=a)
    dy = (accel, dforce, dxi_speed, did, diq, dxi_d, dxi_q, du_tau, speed, i_b)
    extra = dict(i_b=i_b, u_b=u_b, torque=torque, p_term=p_term, feasible=feasible)
    return dy, powers, extra


def _step_rk4(p, pl, s: State, h: Held, dt, soc_of):
    y0 = (s.speed, s.force_cmd, s.xi_speed, s.i_d, s.i_q, s.xi_d, s.xi_q, s.u_tau, s.position, s.charge)
    f = lambda y, tau: _rk4_derivative(p, pl, h, y, tau, soc_of)
    # The four stages run as a loop over the Butcher tableau, not unrolled: each stage's slopes are then
    # materialised once. Unrolled, XLA recomputed every stage's subexpressions inside each consumer
    # (measured ~6,000 fused ops a step against ~4 x 600 for the derivative; docs/model.md, speed notes).
    zeros = tuple(jnp.zeros_like(y) for y in y0)
    e_zero = dict(p_term=jnp.zeros_like(s.speed), feasible=jnp.ones_like(s.speed, dtype=bool))
    last_zero = dict(i_b=jnp.zeros_like(s.speed), u_b=jnp.zeros_like(s.speed), torque=jnp.zeros_like(s.speed),
                     feasible=jnp.ones_like(s.speed, dtype=bool))
    # the power integrals the stages sum: what the run accumulates (STEP_ENERGIES), except the battery
    # in/out split, which is taken from the step's net terminal energy below
    summed = tuple(k for k in STEP_ENERGIES if k not in ("batt_out", "batt_in")) + ("terminal",)
    p_zero = {k: jnp.zeros_like(s.speed) for k in summed}

    def stage(c, x):
        # y: this stage's input state, formed at the end of the previous stage and carried, so it is
        # stored once rather than recomputed inside every fused consumer
        y, k_sum, p_sum, first, _ = c
        a, a_next, w, is_first = x
        k, pw, e = f(y, a * dt)
        y_next = tuple(y0_i + a_next * dt * k_i for y0_i, k_i in zip(y0, k))
        k_sum = tuple(ks + w * ki for ks, ki in zip(k_sum, k))
        p_sum = {n: p_sum[n] + w * pw[n] for n in summed}
        first = dict(p_term=jnp.where(is_first, e["p_term"], first["p_term"]),
                     feasible=jnp.where(is_first, e["feasible"], first["feasible"]))
        last = dict(i_b=e["i_b"], u_b=e["u_b"], torque=e["torque"], feasible=e["feasible"])
        return (y_next, k_sum, p_sum, first, last), None

    dtype = s.speed.dtype
    tableau = (jnp.asarray([0.0, 0.5, 0.5, 1.0], dtype=dtype), jnp.asarray([0.5, 0.5, 1.0, 0.0], dtype=dtype),
               jnp.asarray([1.0, 2.0, 2.0, 1.0], dtype=dtype), jnp.asarray([True, False, False, False]))
    (_, k_sum, p_sum, e1, e4), _ = jax.lax.scan(stage, (y0, zeros, p_zero, e_zero, last_zero), tableau)
    dy = tuple(dt / 6.0 * k for k in k_sum)
    energy = {k: dt / 6.0 * p_sum[k] for k in summed}
    speed_unclamped = s.speed + dy[0]
    stop = h.hold | (speed_unclamped < 0.0)
    speed = jnp.where(stop, 0.0, speed_unclamped)
    energy["brake"] = energy["brake"] + 0.5 * pl.m_eq * (speed_unclamped**2 - speed**2) * h.active
    energy["batt_out"] = jnp.maximum(energy["terminal"], 0.0)
    energy["batt_in"] = jnp.maximum(-energy["terminal"], 0.0)
    fast = dict(i_d=s.i_d + dy[3], i_q=s.i_q + dy[4], u_tau=s.u_tau + dy[7], u_b=e4["u_b"],
                accel=(speed - s.speed) / dt)
    incr = dict(speed=dy[0], force_cmd=dy[1], xi_speed=dy[2], xi_d=dy[5], xi_q=dy[6], position=dy[8],
                charge=dy[9])
    diag = dict(i_b=e4["i_b"], u_b=e4["u_b"], torque=e4["torque"], p_term=e1["p_term"],
                feasible=e1["feasible"] & e4["feasible"], stop=stop, hold=h.hold)
    return fast, incr, energy, diag


def _step_semi_implicit(p, pl, s: State, h: Held, dt, soc_of):
    mot = p.motor
    L, rs, psi = mot.inductance_h, mot.stator_resistance_ohm, mot.magnet_flux_vs
    torque_ref, brake_force, dforce, dxi_speed, error = _driver(p, pl, h, s.speed, s.force_cmd, s.xi_speed, 0.0)
    # motor speed over the step, predicted from the last acceleration (2nd-order accurate midpoint)
    speed_pred = jnp.maximum(s.speed + 0.5 * dt * s.accel, 0.0)
    omega_e = mot.pole_pairs * pl.gear * speed_pred
    id_ref, iq_ref = motor.current_references(mot, torque_ref, omega_e, h.u_max)
    # backward Euler of the decoupled current loop: per axis
    #   L (i' - i)/dt = Kp (i* - i') + xi' - Rs i',   (xi' - xi)/dt = Ki (i* - i')
    kp, ki = pl.kp_i, pl.ki_i
    denom = L / dt + kp + dt * ki + rs
    i_d1 = (L / dt * s.i_d + (kp + dt * ki) * id_ref + s.xi_d) / denom
    i_q1 = (L / dt * s.i_q + (kp + dt * ki) * iq_ref + s.xi_q) / denom
    xi_d1 = s.xi_d + dt * ki * (id_ref - i_d1)
    xi_q1 = s.xi_q + dt * ki * (iq_ref - i_q1)
    u_d, u_q = control.current_pi_voltages(kp, xi_d1, xi_q1, id_ref - i_d1, iq_ref - i_q1, omega_e, L, psi,
                                           i_d1, i_q1)
    sat = u_d * u_d + u_q * u_q > jnp.square(jnp.maximum(h.u_max, 0.0))  # unsaturated solution exceeds the limit
    # saturated: the voltage vector is the PI output at the step-start currents (integrators frozen), put on
    # the limit, as the continuous loop has it. (The PI output at the unsaturated solution i1 points
    # elsewhere, since i1 jumps to the reference within the step: it biased the worst cycle by +0.19 %
    # in energy and peak power by +1-2 % against RK4 at 1 ms, at every step size.)
    u_d0, u_q0 = control.current_pi_voltages(kp, s.xi_d, s.xi_q, id_ref - s.i_d, iq_ref - s.i_q, omega_e, L, psi,
                                             s.i_d, s.i_q)
    to_limit = h.u_max / jnp.maximum(safe_sqrt(u_d0 * u_d0 + u_q0 * u_q0), 1e-9)
    u_ds = jnp.where(sat, u_d0 * to_limit, u_d)
    u_qs = jnp.where(sat, u_q0 * to_limit, u_q)
    # saturated: the plant under the limited voltage, backward Euler (a rotation system), integrators frozen
    a_ = L / dt + rs
    b_ = omega_e * L
    r1 = L / dt * s.i_d + u_ds
    r2 = L / dt * s.i_q + u_qs - omega_e * psi
    det = a_ * a_ + b_ * b_
    i_d = jnp.where(sat, (a_ * r1 + b_ * r2) / det, i_d1)
    i_q = jnp.where(sat, (a_ * r2 - b_ * r1) / det, i_q1)
    xi_d = jnp.where(sat, s.xi_d, xi_d1)  # increments are taken as xi' - xi: exact for the frozen case
    xi_q = jnp.where(sat, s.xi_q, xi_q1)
    # mechanics: explicit (symplectic) Euler with the new torque
    torque = pl.kt * i_q
    accel, f_motor, f_roll, f_aero, f_grade, f_brake = _road_accel(p, pl, h, s.speed, torque, brake_force)
    speed_unclamped = s.speed + dt * accel
    speed = jnp.where(h.hold, 0.0, jnp.maximum(speed_unclamped, 0.0))
    v_mid = 0.5 * (s.speed + speed_unclamped)  # makes sum(F v_mid dt) = delta KE exactly
    omega_mid = v_mid * pl.gear
    p_ac, p_dc, p_term = _electrical_power(p, pl, torque, omega_mid, u_ds, u_qs, i_d, i_q, h.aux_w)
    i_b, u_b, ocv_pack, feasible = _battery_powers(p, pl, None, s.u_tau, p_term, h.ocv_pack)
    decay = pl.rc_decay
    u_tau = battery.rc_exact_step(s.u_tau, i_b, pl.r_tau, decay)
    rc_loss = battery.rc_exact_loss(s.u_tau, i_b, pl.r_tau, pl.tau, dt, decay)
    a = h.active
    clamp = 0.5 * pl.m_eq * (speed_unclamped**2 - speed**2)
    terminal = p_term * dt * a
    energy = _powers_dict(
        chem=ocv_pack * i_b * dt * a, terminal=terminal, batt_out=jnp.maximum(terminal, 0.0),
        batt_in=jnp.maximum(-terminal, 0.0), aux=h.aux_w * dt, inverter=(p_dc - p_ac) * dt * a,
        copper=motor.copper_loss(mot, i_d, i_q) * dt * a, gear=(torque * omega_mid - f_motor * v_mid) * dt * a,
        rolling=f_roll * v_mid * dt * a, aero=f_aero * v_mid * dt * a, grade=f_grade * v_mid * dt * a,
        brake=(f_brake * v_mid * dt + clamp) * a, battery_loss=(pl.r_ss * i_b * i_b * dt + rc_loss) * a,
        sq_err=error * error * dt * a, time=dt * a)
    fast = dict(i_d=i_d, i_q=i_q, u_tau=u_tau, u_b=u_b, accel=(speed - s.speed) / dt)
    incr = dict(speed=dt * accel, force_cmd=dt * dforce, xi_speed=dt * dxi_speed, xi_d=xi_d - s.xi_d,
                xi_q=xi_q - s.xi_q, position=0.5 * dt * (s.speed + speed), charge=dt * i_b)
    diag = dict(i_b=i_b, u_b=u_b, torque=torque, p_term=p_term, feasible=feasible,
                stop=h.hold | (speed_unclamped < 0.0), hold=h.hold)
    return fast, incr, energy, diag


# ----------------------------------------------------------------------------------------------
# the scan
# ----------------------------------------------------------------------------------------------

class Outputs(NamedTuple):
    scalars: dict
    traces: dict | None


def initial_state(p: BusParams, pl: Plant, initial_speed=0.0) -> State:
    ocv_pack = p.battery.cells_series * battery.ocv_cell(p.battery.ocv_coefficients, p.battery.initial_soc)
    z = jnp.zeros_like(ocv_pack)
    return State(speed=z + initial_speed, force_cmd=z, xi_speed=z, i_d=z, i_q=z, xi_d=z, xi_q=z, u_tau=z, u_b=ocv_pack,
                 accel=z, position=z, charge=z)


def _stored_energy(p, pl, s: State):
    """Kinetic + magnetic + RC-capacitor energy (J)."""
    return (0.5 * pl.m_eq * s.speed**2 + motor.magnetic_energy(p.motor, s.i_d, s.i_q)
            + 0.5 * pl.c_tau * s.u_tau**2)


@partial(jax.jit, static_argnames=("config",))
def simulate(params: BusParams, inputs: ModelInputs, config: SimConfig) -> Outputs:
    """Run one sample over a prepared cycle. Pure; vmap it for batches."""
    p = params
    dt = config.dt
    pl = make_plant(p)
    pl = pl._replace(rc_decay=jnp.exp(-dt / pl.tau), one=pl.m_eq / pl.m_eq)
    step = _step_rk4 if config.integrator == "rk4" else _step_semi_implicit
    s0 = initial_state(p, pl, inputs.initial_speed)
    soc0 = p.battery.initial_soc

    big = _f(3.0e38)
    acc0 = {k: _f(0.0) for k in ENERGIES}
    ext0 = dict(p_max=-big, p_min=big, u_min=big, soc_min=big, infeasible=_f(0.0))

    def block(carry, xs_block):
        s_base, totals, ext = carry
        zero_delta = {k: jnp.zeros_like(getattr(s_base, k)) for k in SLOW}

        def inner(c, x):
            # slow states are carried as (value at block start) + (in-block increment): float32 keeps
            # increments far below the state's own resolution (dt * accel vs. speed), no drift
            fast_state, delta, acc, ext = c
            v_cmd, a_cmd, aux_w, active, stop_cmd = x
            s = fast_state._replace(**{k: getattr(s_base, k) + delta[k] for k in SLOW})
            soc_of = lambda dq: soc0 - (s_base.charge + delta["charge"] + (dq - s.charge)) / pl.capacity_c
            soc = soc_of(s.charge)
            h = _hold_values(p, pl, s, (v_cmd, a_cmd, aux_w, active, stop_cmd, s.position, soc), inputs)
            fast, incr, energy, diag = step(p, pl, s, h, dt, soc_of)
            delta = {k: delta[k] + incr[k] for k in SLOW}
            delta["speed"] = jnp.where(diag["stop"], -s_base.speed, delta["speed"])
            delta["xi_speed"] = jnp.where(diag["hold"], -s_base.xi_speed, delta["xi_speed"])
            acc = {k: acc[k] + energy[k] for k in STEP_ENERGIES}
            on = active > 0
            soc_new = soc0 - (s_base.charge + delta["charge"]) / pl.capacity_c
            ext = dict(p_max=jnp.where(on, jnp.maximum(ext["p_max"], diag["p_term"]), ext["p_max"]),
                       p_min=jnp.where(on, jnp.minimum(ext["p_min"], diag["p_term"]), ext["p_min"]),
                       u_min=jnp.where(on, jnp.minimum(ext["u_min"], diag["u_b"]), ext["u_min"]),
                       soc_min=jnp.minimum(ext["soc_min"], soc_new),
                       infeasible=ext["infeasible"] + jnp.where(diag["feasible"], 0.0, active))
            return (fast_state._replace(**fast), delta, acc, ext), (diag["i_b"], diag["u_b"], diag["torque"],
                                                                    h.aux_w)

        v_cmd_b, a_cmd_b, aux_base_b, active_b = xs_block
        aux_w_b, stop_b = _block_inputs(p, pl, v_cmd_b, a_cmd_b, aux_base_b, active_b)
        zero = {k: _f(0.0) for k in STEP_ENERGIES}
        (s_fast, delta, blk, ext), last = jax.lax.scan(inner, (s_base, zero_delta, zero, ext),
                                                       (v_cmd_b, a_cmd_b, aux_w_b, active_b, stop_b))
        blk = dict(blk, time=dt * jnp.sum(active_b),
                   terminal=blk["batt_out"] - blk["batt_in"])
        totals = {k: totals[k] + blk[k] for k in ENERGIES}
        s_out = s_fast._replace(**{k: getattr(s_base, k) + delta[k] for k in SLOW})
        trace = None
        if config.trace:
            i_b, u_b, torque, aux_w = (t[-1] for t in last)
            blk_time = jnp.maximum(blk["time"], 1e-9)
            trace = dict(speed=s_out.speed, position=s_out.position,
                         elevation=_lookup(inputs.elevation, inputs.grade_dx, s_out.position),
                         battery_power=blk["terminal"] / blk_time, battery_current=i_b, battery_voltage=u_b,
                         soc=soc0 - s_out.charge / pl.capacity_c, torque=torque,
                         motor_speed=s_out.speed * pl.gear, aux_power=blk["aux"] / blk_time)
        return (s_out, totals, ext), trace

    xs = (inputs.speed_cmd, inputs.accel_cmd, inputs.aux_base_w, inputs.active)
    (s_end, tot, ext), traces = jax.lax.scan(block, (s0, acc0, ext0), xs)

    distance = s_end.position
    duration = tot["time"]
    stored = _stored_energy(p, pl, s_end) - _stored_energy(p, pl, s0)
    sinks = (tot["aux"] + tot["inverter"] + tot["copper"] + tot["gear"] + tot["rolling"] + tot["aero"]
             + tot["grade"] + tot["brake"] + tot["battery_loss"] + stored)
    gross = jnp.maximum(tot["batt_out"] + tot["batt_in"] + tot["battery_loss"], 1.0)
    residual = (tot["chem"] - sinks) / gross
    kwh = lambda e: e / J_PER_KWH
    soc_final = soc0 - s_end.charge / pl.capacity_c
    scalars = dict(
        energy_per_km_kwh=kwh(tot["terminal"]) / jnp.maximum(distance / 1000.0, 1e-6),
        distance_km=distance / 1000.0, duration_s=duration,
        battery_energy_out_kwh=kwh(tot["batt_out"]), regen_energy_kwh=kwh(tot["batt_in"]),
        net_battery_energy_kwh=kwh(tot["terminal"]), aux_energy_kwh=kwh(tot["aux"]),
        loss_rolling_kwh=kwh(tot["rolling"]), loss_aero_kwh=kwh(tot["aero"]), grade_energy_kwh=kwh(tot["grade"]),
        loss_copper_kwh=kwh(tot["copper"]), loss_inverter_kwh=kwh(tot["inverter"]), loss_gear_kwh=kwh(tot["gear"]),
        loss_battery_kwh=kwh(tot["battery_loss"]), loss_brake_kwh=kwh(tot["brake"]),
        peak_power_kw=ext["p_max"] / 1000.0, peak_regen_power_kw=jnp.maximum(-ext["p_min"], 0.0) / 1000.0,
        min_soc=jnp.minimum(ext["soc_min"], soc0), final_soc=soc_final, min_voltage_v=ext["u_min"],
        speed_rmse_kmh=3.6 * safe_sqrt(tot["sq_err"] / jnp.maximum(duration, 1e-9)),
        energy_balance_residual=residual,
        infeasible_steps=ext["infeasible"],
        kinetic_energy_end_kwh=kwh(0.5 * pl.m_eq * s_end.speed**2),
    )
    return Outputs(scalars=scalars, traces=traces)


# ----------------------------------------------------------------------------------------------
# one nominal run, for people
# ----------------------------------------------------------------------------------------------

def traces_frame(traces: dict, config: SimConfig, inputs: ModelInputs) -> pd.DataFrame:
    n = np.asarray(traces["speed"]).shape[0]
    cmd = np.asarray(inputs.speed_cmd)
    # command at block end = next block's first sample (or the last one)
    cmd_end = np.concatenate([cmd[1:, 0], cmd[-1:, -1]])
    active = np.asarray(inputs.active).reshape(n, -1).max(axis=1) > 0
    df = pd.DataFrame({
        "time_s": config.steps_per_block * config.dt * np.arange(1, n + 1),
        "speed_kmh": 3.6 * np.asarray(traces["speed"]),
        "speed_cmd_kmh": 3.6 * cmd_end,
        "position_m": np.asarray(traces["position"]),
        "elevation_m": np.asarray(traces["elevation"]),
        "battery_power_kw": np.asarray(traces["battery_power"]) / 1000.0,
        "battery_current_a": np.asarray(traces["battery_current"]),
        "battery_voltage_v": np.asarray(traces["battery_voltage"]),
        "soc": np.asarray(traces["soc"]),
        "motor_torque_nm": np.asarray(traces["torque"]),
        "motor_speed_rpm": np.asarray(traces["motor_speed"]) * 60.0 / (2.0 * np.pi),
        "aux_power_kw": np.asarray(traces["aux_power"]) / 1000.0,
    })
    return df[active].reset_index(drop=True)


def run(cycle: Cycle, params: BusParams | None = None, config: SimConfig | None = None, trace: bool = False):
    """Simulate one cycle; returns (dict of Python floats, traces DataFrame or None)."""
    params = load_params() if params is None else params
    config = config or SimConfig()
    warn_if_slow_loops()
    if trace and not config.trace:
        config = dataclasses.replace(config, trace=True)
    inputs = prepare_inputs(cycle, config)
    out = simulate(params, inputs, config)
    scalars = {k: float(v) for k, v in out.scalars.items()}
    df = traces_frame(out.traces, config, inputs) if config.trace else None
    return scalars, df
