"""The recorded net rises of the synthetic extremes reproduce the paper's simulated energies (the one figure
of Table 6 the paper does not give, fitted by cycles.synth.extremes.fit_net_rise)."""

import pytest

from ebus_mc import model
from ebus_mc.cycles.io import load_cycle
from ebus_mc.cycles.synth import BEST_NET_RISE_M, WORST_NET_RISE_M
from ebus_mc.cycles.synth.extremes import TARGETS, preset_energy
from ebus_mc.params import load_params
from ebus_mc.runs.engine import run_status


@pytest.mark.slow
@pytest.mark.parametrize("name,rise", [("best", BEST_NET_RISE_M), ("worst", WORST_NET_RISE_M)])
def test_recorded_net_rise_gives_the_papers_energy(name, rise):
    """The recorded value is the fit: its energy is the target to the 1 m rounding, and 2 m either side the
    energy lies on either side of the target; the built-in file is that preset."""
    target = TARGETS[name]
    params = load_params()
    at = preset_energy(name, rise, params)
    assert run_status(at["scalars"], params) == "ok"
    assert at["energy_per_km_kwh"] == pytest.approx(target, abs=0.003)
    assert preset_energy(name, rise - 2.0, params)["energy_per_km_kwh"] < target < preset_energy(
        name, rise + 2.0, params)["energy_per_km_kwh"]
    s, _ = model.run(load_cycle(name), params)
    assert s["energy_per_km_kwh"] == pytest.approx(at["energy_per_km_kwh"], rel=1e-4)
