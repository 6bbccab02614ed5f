"""The inverter: the loss model against Fig 6, the map option, and the direction of eta."""

import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.paper import paper_values
from ebus_mc.params import load_params
from ebus_mc.physics import inverter
from physics_reference import make_cycle, pf

# Fig 6 as read from the authors' model (data/paper_reference.toml); NaN: outside the envelope
_FIG6 = paper_values("fig6_inverter")
FIG6_TORQUE = list(_FIG6["torque_nm"])
FIG6_SPEED = list(_FIG6["speed_rad_s"])
FIG6 = np.array(_FIG6["efficiency"])
#: the one point no loss growing with current can meet together with (326 N m, 8 rad/s)
CORNER = (109.0, 8.0)


def _model_eta(p, torque, speed):
    p = load_params() if p is None else p
    return float(inverter.efficiency(inverter.prepare(p.inverter, p.motor), torque, speed))


def test_loss_model_reproduces_fig6_within_0p02():
    p = load_params()
    errors = {}
    for i, t in enumerate(FIG6_TORQUE):
        for j, w in enumerate(FIG6_SPEED):
            if not np.isnan(FIG6[i, j]):
                errors[(t, w)] = _model_eta(p, t, w) - FIG6[i, j]
                # motoring and regenerating look up the same map at |T|
                assert _model_eta(p, -t, w) == pytest.approx(errors[(t, w)] + FIG6[i, j], abs=1e-6)
    fitted = {k: e for k, e in errors.items() if k != CORNER}
    assert len(fitted) == 35
    worst = max(fitted, key=lambda k: abs(fitted[k]))
    assert abs(fitted[worst]) <= 0.02, (worst, fitted[worst])
    assert abs(errors[CORNER]) < 0.12  # measured +0.110: see the next test for why it cannot be met


def test_fig6_corner_is_inconsistent_with_a_loss_growing_in_current():
    """At 8 rad/s, eta = 0.15 at 109 N m needs more loss (at 30 A) than eta = 0.50 at 326 N m allows (at 91 A),
    both within 0.02: no converter loss that grows with current meets both."""
    p = load_params()
    kt = 1.5 * pf(p, "motor.pole_pairs") * pf(p, "motor.magnet_flux_vs")
    rs = pf(p, "motor.stator_resistance_ohm")
    p_el = lambda t, w: t * w + 1.5 * rs * (t / kt) ** 2
    loss_needed_low_current = p_el(109.0, 8.0) * (1.0 / (0.15 + 0.02) - 1.0)     # at least this
    loss_allowed_high_current = p_el(326.0, 8.0) * (1.0 / (0.50 - 0.02) - 1.0)   # at most this
    assert loss_needed_low_current > loss_allowed_high_current


def test_dc_power_divides_motoring_and_multiplies_regeneration():
    eta = 0.9
    assert float(inverter.dc_power(10000.0, eta)) == pytest.approx(10000.0 / eta)
    assert float(inverter.dc_power(-10000.0, eta)) == pytest.approx(-10000.0 * eta)


def test_measured_map_from_toml_replaces_the_loss_model(tmp_path):
    """A user's map (TOML): with a flat 0.9 the inverter loses exactly 10 % of the DC power while motoring."""
    path = tmp_path / "map.toml"
    path.write_text("[inverter]\n"
                    "torque_grid_nm = { value = [0.0, 2100.0], unit = \"N m\" }\n"
                    "speed_grid_rad_s = { value = [0.0, 450.0], unit = \"rad/s\" }\n"
                    "efficiency = { value = [[0.9, 0.9], [0.9, 0.9]], unit = \"-\" }\n")
    p = load_params(path)
    assert isinstance(inverter.prepare(p.inverter, p.motor), inverter.Table)
    assert _model_eta(p, 500.0, 100.0) == pytest.approx(0.9, abs=1e-6)
    # motoring only (a ramp and a hold, no braking): inverter loss = (1 - eta) x DC power into it
    t = np.arange(0.0, 60.0, 0.5)
    v = np.interp(t, [0.0, 15.0], [0.0, 10.0])
    s, _ = model.run(make_cycle(t, v, "ramp"), p)
    dc_in = s["net_battery_energy_kwh"] - s["aux_energy_kwh"]
    assert s["loss_inverter_kwh"] == pytest.approx(0.1 * dc_in, rel=1e-3)
    with pytest.raises(ValueError, match="efficiency"):
        load_params(overrides={"inverter.torque_grid_nm": [0.0, 2100.0]})


def test_fig6_table_as_a_parameter_file_reproduces_every_point(tmp_path):
    """The table option with the paper's own map: every Fig 6 point exactly (the corner too), held at the
    grid's edges, and a whole run on it books an inverter loss (the map is what the run uses: the flat-map
    test above checks the bookkeeping exactly)."""
    from ebus_mc.cycles.io import load_cycle
    from ebus_mc.paper import fig6_inverter_map_toml

    path = tmp_path / "fig6.toml"
    path.write_text(fig6_inverter_map_toml())
    p = load_params(path)
    assert isinstance(inverter.prepare(p.inverter, p.motor), inverter.Table)
    for i, t in enumerate(FIG6_TORQUE):
        for j, w in enumerate(FIG6_SPEED):
            if not np.isnan(FIG6[i, j]):
                assert _model_eta(p, t, w) == pytest.approx(FIG6[i, j], abs=1e-6), (t, w)
                assert _model_eta(p, -t, w) == pytest.approx(FIG6[i, j], abs=1e-6), (t, w)
    assert _model_eta(p, 50.0, 2.0) == pytest.approx(FIG6[0, 0], abs=1e-6)  # held at the grid's edges
    s_map, _ = model.run(load_cycle("reference"), p)
    s_fit, _ = model.run(load_cycle("reference"), load_params())
    assert s_map["loss_inverter_kwh"] > 0.0 and s_map["loss_inverter_kwh"] != s_fit["loss_inverter_kwh"]
