"""Auxiliary power: base load + electric HVAC, shifted from the trace's temperature (physics/auxiliary.py)."""

import jax.numpy as jnp
import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.params import load_params
from ebus_mc.physics import auxiliary
from physics_reference import make_cycle, pf

ELECTRIC = {"auxiliary.heating_electric_share": 1.0, "auxiliary.heating_cop": 1.0}
HEAT_PUMP = {"auxiliary.heating_electric_share": 1.0, "auxiliary.heating_cop": 2.5}


def _aux(p, trace_w, ambient_c):
    a = p.auxiliary
    return np.asarray(auxiliary.aux_power(a, jnp.asarray(trace_w, jnp.float32), auxiliary.hvac_offset(a, ambient_c)))


def _trace():
    rng = np.random.default_rng(3)
    return np.clip(rng.gamma(2.0, 1300.0, 500), 300.0, 9000.0)  # the validation trace's range (0.3-9 kW)


@pytest.mark.parametrize("overrides", [{}, ELECTRIC, HEAT_PUMP])
def test_aux_at_the_trace_temperature_equals_the_trace(overrides):
    p = load_params(overrides=overrides)
    trace = _trace()
    np.testing.assert_allclose(_aux(p, trace, pf(p, "auxiliary.hvac_reference_temperature_c")), trace, rtol=1e-6)


@pytest.mark.parametrize("overrides", [{}, ELECTRIC, HEAT_PUMP])
def test_aux_never_below_base_load_above_the_comfort_band(overrides):
    """Warmer than the trace's 5 C, the heating share of the trace goes away, but never below the base load
    (nor below the trace where it was lower); a cycle without a trace (constant) never below the base."""
    p = load_params(overrides=overrides)
    base = pf(p, "auxiliary.base_power_w")
    trace = _trace()
    for t_amb in (18.0, 20.0, 22.0, 30.0, 40.0):
        assert np.all(_aux(p, trace, t_amb) >= np.minimum(trace, base) - 1e-3)
        assert float(_aux(p, [pf(p, "auxiliary.constant_power_w")], t_amb)[0]) >= base - 1e-3


def test_electric_heating_draws_more_in_the_cold_by_the_stated_relation():
    """Heating demand Q (W/K) below the comfort point, divided by the COP when electric: from 5 C to -10 C,
    +Q x 15 K / COP; a fuel-fired heater (the paper's bus) adds nothing electric."""
    trace = _trace()
    for overrides, cop in ((ELECTRIC, 1.0), (HEAT_PUMP, 2.5)):
        p = load_params(overrides=overrides)
        q = pf(p, "auxiliary.heating_w_per_k")
        extra = _aux(p, trace, -10.0) - _aux(p, trace, 5.0)
        np.testing.assert_allclose(extra, q * 15.0 / cop, rtol=1e-5)
    fuel = load_params()
    assert pf(fuel, "auxiliary.heating_electric_share") == 0.0
    np.testing.assert_allclose(_aux(fuel, trace, -10.0), _aux(fuel, trace, 5.0), rtol=1e-6)


def test_cooling_above_the_comfort_band():
    p = load_params()
    extra = float(_aux(p, [2600.0], 32.0)[0]) - 2600.0
    assert extra == pytest.approx(pf(p, "auxiliary.cooling_w_per_k") * 10.0 / pf(p, "auxiliary.cooling_cop"), rel=1e-5)


def test_the_run_integrates_the_hvac_relation():
    """An electrically heated bus at -10 C standing for 100 s (no trace): (constant + Q 15 K) x 100 s."""
    p = load_params(overrides=dict(ELECTRIC, **{"environment.ambient_temperature_c": -10.0}))
    t = np.arange(0.0, 100.01, 1.0)
    s, _ = model.run(make_cycle(t, np.zeros_like(t), "stand"), p)
    expected = (pf(p, "auxiliary.constant_power_w") + pf(p, "auxiliary.heating_w_per_k") * 15.0) * 100.0 / 3.6e6
    assert s["aux_energy_kwh"] == pytest.approx(expected, rel=1e-3)
