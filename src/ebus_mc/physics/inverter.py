"""Inverter efficiency map over motor torque and speed (Fig 6 of the reference paper).

Bilinear interpolation written as products of hat-function weights, unrolled
over the (small, static-size) grid into plain elementwise arithmetic: no
gather and no dot, so XLA fuses it with the rest of the step (a dot per step
under vmap made the whole model 3x slower). Outside the grid the edge values
hold. ``prepare`` computes the reciprocal spacings once per run.
"""

from typing import Any, NamedTuple

import jax.numpy as jnp


class Table(NamedTuple):
    torque: Any       # (nt,) grid
    torque_up: Any    # (nt,) 1 / (grid[i] - grid[i-1]) (first: unused)
    torque_down: Any  # (nt,) 1 / (grid[i+1] - grid[i]) (last: unused)
    speed: Any
    speed_up: Any
    speed_down: Any
    efficiency: Any   # (nt, ns)


def _spacings(grid):
    gap = grid[1:] - grid[:-1]
    up = jnp.concatenate([jnp.ones_like(grid[:1]), 1.0 / gap])
    down = jnp.concatenate([1.0 / gap, jnp.ones_like(grid[:1])])
    return up, down


def prepare(inverter) -> Table:
    tu, td = _spacings(inverter.torque_grid_nm)
    su, sd = _spacings(inverter.speed_grid_rad_s)
    return Table(inverter.torque_grid_nm, tu, td, inverter.speed_grid_rad_s, su, sd, inverter.efficiency)


def _hat_weights(grid, up, down, x):
    """Interpolation weights of x (clipped to the grid) on each grid node, as a list."""
    n = grid.shape[-1]
    x = jnp.clip(x, grid[0], grid[n - 1])
    weights = []
    for i in range(n):
        rising = (x - grid[i - 1]) * up[i] if i > 0 else None
        falling = (grid[i + 1] - x) * down[i] if i < n - 1 else None
        if rising is None:
            w = falling
        elif falling is None:
            w = rising
        else:
            w = jnp.minimum(rising, falling)
        weights.append(jnp.clip(w, 0.0, 1.0))
    return weights


def efficiency(table: Table, torque_nm, speed_rad_s):
    wt = _hat_weights(table.torque, table.torque_up, table.torque_down, jnp.abs(torque_nm))
    ws = _hat_weights(table.speed, table.speed_up, table.speed_down, jnp.abs(speed_rad_s))
    out = 0.0
    for i, a in enumerate(wt):
        row = 0.0
        for j, b in enumerate(ws):
            row = row + b * table.efficiency[i, j]
        out = out + a * row
    # The hat weights sum to 1 (a partition of unity), so this division changes nothing numerically
    # but marks the value "expensive": XLA then computes it once instead of duplicating the whole
    # map into each consumer fusion (measured: 3 copies, a third of the step's arithmetic).
    return out / (sum(wt) * sum(ws))


def dc_power(ac_power_w, eta):
    """DC-link power for a given AC power: motoring draws P/eta, regeneration returns P*eta."""
    return jnp.where(ac_power_w >= 0.0, ac_power_w / eta, ac_power_w * eta)
