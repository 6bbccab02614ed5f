"""Least-squares fit of the inverter loss model to the Fig 6 points (docs/model.md, "Inverter").

    .venv/bin/python benchmarks/inverter_fit.py [--json FILE] [--write-map FILE]

Model (``physics.inverter.loss_w``): P_loss = P0 + a I + b I^2 + c / omega, with I = |T| / k_t the
torque-producing phase-current amplitude and omega the motor speed, both clipped to the map's
edges as the paper clips its lookup; efficiency eta = P_el / (P_el + P_loss) with
P_el = |T| omega + 3/2 R_s I^2 (the motor's electrical power, copper included). Fitted to
efficiency (the table's quantity) by least squares on every point except (109 N m, 8 rad/s),
which no loss that grows with current can meet together with (326 N m, 8 rad/s): the first needs
>= 4.4 kW of loss at 30 A, the second <= 3.6 kW at 91 A (both within 0.02 of their efficiency).
Prints the coefficients as nominal.toml lines and the residual at every point. ``--write-map FILE``
writes the table itself as a parameter file (``ebus-mc simulate --params FILE``): the paper's map in
place of the loss model, every Fig 6 point exactly.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.optimize import least_squares

from ebus_mc.paper import paper_values
from ebus_mc.params import load_params

#: Fig 6 as read from the authors' model (data/paper_reference.toml); NaN: outside the envelope.
_FIG6 = paper_values("fig6_inverter")
TORQUE_NM = np.array(_FIG6["torque_nm"])
SPEED_RAD_S = np.array(_FIG6["speed_rad_s"])
EFFICIENCY = np.array(_FIG6["efficiency"])
EXCLUDED = ((109.0, 8.0),)


def points():
    tt, ww = np.meshgrid(TORQUE_NM, SPEED_RAD_S, indexing="ij")
    m = ~np.isnan(EFFICIENCY)
    return tt[m], ww[m], EFFICIENCY[m]


def model_efficiency(x, torque, speed, kt, rs):
    p0, a, b, c = x
    i = np.abs(torque) / kt
    p_el = np.abs(torque) * speed + 1.5 * rs * i * i
    loss = p0 + a * i + b * i * i + c / speed
    return p_el / (p_el + loss)


def fit():
    p = load_params()
    kt = 1.5 * float(p.motor.pole_pairs) * float(p.motor.magnet_flux_vs)
    rs = float(p.motor.stator_resistance_ohm)
    t, w, e = points()
    keep = np.ones(t.size, bool)
    for te, we in EXCLUDED:
        keep &= ~((t == te) & (w == we))
    res = least_squares(lambda x: (model_efficiency(x, t, w, kt, rs) - e)[keep], x0=[1500.0, 5.0, 0.01, 5000.0],
                        bounds=(0.0, np.inf), x_scale=[1000.0, 5.0, 0.01, 5000.0])
    r = model_efficiency(res.x, t, w, kt, rs) - e
    return dict(p0_w=res.x[0], a_w_per_a=res.x[1], b_ohm=res.x[2], c_w_rad_s=res.x[3], kt=kt, rs=rs,
                residual=[dict(torque_nm=float(a), speed_rad_s=float(b), table=float(c), fit=float(c + d),
                               error=float(d), fitted=bool(k)) for a, b, c, d, k in zip(t, w, e, r, keep)],
                max_abs_error_fitted=float(np.abs(r[keep]).max()), rms_error_fitted=float(np.sqrt(np.mean(r[keep] ** 2))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the fit and residuals to this file")
    ap.add_argument("--write-map", help="write the Fig 6 table as a parameter file (--params) to this path")
    args = ap.parse_args(argv)
    if args.write_map:
        from ebus_mc.paper import fig6_inverter_map_toml

        with open(args.write_map, "w") as fh:
            fh.write(fig6_inverter_map_toml())
        print(f"Fig 6 map written to {args.write_map} (use: ebus-mc simulate --params {args.write_map})")
    f = fit()
    print(f"loss_constant_w = {f['p0_w']:.1f}\nloss_linear_w_per_a = {f['a_w_per_a']:.4f}\n"
          f"loss_quadratic_ohm = {f['b_ohm']:.6f}\nloss_speed_w_rad_s = {f['c_w_rad_s']:.1f}")
    print(f"max |error| {f['max_abs_error_fitted']:.4f}, rms {f['rms_error_fitted']:.4f} (fitted points)")
    for r in f["residual"]:
        print(f"  {r['torque_nm']:6.0f} N m {r['speed_rad_s']:5.0f} rad/s  table {r['table']:.2f}  fit {r['fit']:.3f}  "
              f"error {r['error']:+.3f}{'' if r['fitted'] else '  (not fitted)'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(f, fh, indent=2)


if __name__ == "__main__":
    main()
