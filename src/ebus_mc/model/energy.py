"""The energy integrals of a run, declared once.

Each ``EnergyTerm`` names an integral of a power over time: its power at one instant (a function
of the parameters, the plant constants and the ``instant.Instant`` quantities), its sign in the
energy balance, and the scalar output (kWh) it becomes. Everything else derives from
``ENERGY_TERMS``: the ``Energies`` tuple the steppers return, the step-by-step accumulation of
both integrators, the per-block sums, the balance residual and the kWh entries of
``outputs.SCALAR_OUTPUTS``.

The balance (``outputs.balance_residual``): the terms with ``balance = +1`` (energy drawn from the
cells' open-circuit voltage) equal the terms with ``balance = -1`` (every sink: auxiliaries and each
loss, grade work) plus the change of stored energy (kinetic, magnetic, RC capacitor). A loss that
is booked here but not taken out of the power flow (or the reverse) shows up as a residual.

A new loss term is one entry here plus the physics that takes its power out of the flow
(docs/INTERFACES.md, "A new energy-loss term").
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from ..physics import motor


class EnergyTerm(NamedTuple):
    name: str
    #: +1: a source of the energy balance, -1: a sink, 0: not part of it (bookkeeping, diagnostics)
    balance: int
    #: scalar output in kWh (None: internal only)
    output: str | None
    #: power (W) at one instant: ``power(params, plant, instant)``, before the active-cycle mask
    power: Callable[[Any, Any, Any], Any]
    #: per-block value computed from the block's step sums instead of summing ``power`` step by step:
    #: ``per_block(block_sums, active, dt)`` (None: summed step by step)
    per_block: Callable[[Any, Any, float], Any] | None = None
    doc: str = ""


ENERGY_TERMS: tuple[EnergyTerm, ...] = (
    EnergyTerm("chem", +1, "cell_energy_kwh", lambda p, pl, x: x.ocv_pack * x.i_b,
               doc="drawn from the cells' open-circuit voltage, u_oc i_b (negative while charging)"),
    EnergyTerm("line", +1, "line_energy_kwh", lambda p, pl, x: pl.line_v * x.i_line,
               doc="drawn from the overhead line at its no-load voltage, E i_line (negative while feeding back); "
                   "traction, auxiliaries and in-motion charging on the wire"),
    EnergyTerm("charge", 0, "charge_energy_kwh", lambda p, pl, x: x.p_chg,
               doc="put into the battery terminals by in-motion charging on the wire (not part of the demand)"),
    EnergyTerm("batt_out", 0, "battery_energy_out_kwh", lambda p, pl, x: jnp.maximum(x.p_term, 0.0),
               doc="delivered at the pack terminals"),
    EnergyTerm("batt_in", 0, "regen_energy_kwh", lambda p, pl, x: jnp.maximum(-x.p_term, 0.0),
               doc="returned to the pack terminals (regeneration)"),
    # exact per block: the block's out - in (keeps the net terminal energy out of the per-step work)
    EnergyTerm("terminal", 0, "net_battery_energy_kwh", lambda p, pl, x: x.p_term,
               per_block=lambda blk, active, dt: blk.batt_out - blk.batt_in,
               doc="net at the pack terminals (the paper's and the measurement's energy)"),
    EnergyTerm("aux", -1, "aux_energy_kwh", lambda p, pl, x: x.aux_w, doc="auxiliary loads"),
    EnergyTerm("inverter", -1, "loss_inverter_kwh", lambda p, pl, x: x.p_dc - x.p_ac,
               doc="inverter: DC-link power minus AC power into the motor"),
    EnergyTerm("copper", -1, "loss_copper_kwh", lambda p, pl, x: motor.copper_loss(p.motor, x.i_d, x.i_q),
               doc="motor stator copper, 3/2 R_s |i_s|^2"),
    EnergyTerm("gear", -1, "loss_gear_kwh", lambda p, pl, x: x.torque * x.omega_r - x.f_motor * x.v,
               doc="gear: shaft power minus wheel power"),
    EnergyTerm("rolling", -1, "loss_rolling_kwh", lambda p, pl, x: x.f_roll * x.v, doc="rolling resistance"),
    EnergyTerm("aero", -1, "loss_aero_kwh", lambda p, pl, x: x.f_aero * x.v, doc="aerodynamic drag"),
    EnergyTerm("grade", -1, "grade_energy_kwh", lambda p, pl, x: x.f_grade * x.v,
               doc="work against grade (negative downhill: potential energy recovered)"),
    # the integrators add the kinetic energy a clamp to standstill removes (see ``CLAMP_TERM``)
    EnergyTerm("brake", -1, "loss_brake_kwh", lambda p, pl, x: x.f_brake * x.v, doc="friction brakes"),
    EnergyTerm("battery_loss", -1, "loss_battery_kwh", lambda p, pl, x: pl.r_ss * x.i_b * x.i_b + x.rc_loss_w,
               doc="battery internal: R_ss i_b^2 + u_tau^2 / R_tau"),
    EnergyTerm("charger", -1, "loss_charger_kwh",
               lambda p, pl, x: x.p_chg * (1.0 / p.supply.charger_efficiency - 1.0),
               doc="on-board charger from the line to the battery, p_chg (1 / eta_charger - 1)"),
    EnergyTerm("line_loss", -1, "loss_line_kwh", lambda p, pl, x: pl.line_r * x.i_line * x.i_line,
               doc="overhead line and feeder, R_line i_line^2 (zero off the wire)"),
    EnergyTerm("sq_err", 0, None, lambda p, pl, x: x.error * x.error, doc="squared speed error (m2/s2 s)"),
    # exact per block: a sum of 0/1 flags times dt
    EnergyTerm("time", 0, None, lambda p, pl, x: jnp.ones_like(x.p_term),
               per_block=lambda blk, active, dt: dt * jnp.sum(active), doc="time inside the cycle (s)"),
)

#: The term that books the kinetic energy removed when a step's speed is clamped to standstill.
CLAMP_TERM = "brake"

ENERGY_NAMES = tuple(t.name for t in ENERGY_TERMS)
TERMS = {t.name: t for t in ENERGY_TERMS}

#: One field per energy term (J), in declaration order; a frozen PyTree.
Energies = NamedTuple("Energies", [(n, Any) for n in ENERGY_NAMES])

#: The terms summed step by step (the others are exact per-block values). Auxiliary energy stays a
#: step-by-step sum: a block reduction compiled differently for different batch shapes (a 4096-sample
#: shard summed in another order, 3e-7 apart).
STEP_TERMS = tuple(t.name for t in ENERGY_TERMS if t.per_block is None)


def term_powers(p, pl, x, names=ENERGY_NAMES) -> dict:
    """Power (W) of each named term at the instant ``x``, masked by the instant's active flag."""
    return {n: TERMS[n].power(p, pl, x) * x.active for n in names}
