"""Every error that suggests a name suggests the closest one (difflib), whatever kind of name it is."""

from __future__ import annotations

import pytest

from ebus_mc._names import close_names, did_you_mean


def test_close_names_by_the_whole_name_or_its_last_part():
    known = ["vehicle.mass_kg", "vehicle.passenger_mass_kg", "vehicle.passengers"]
    assert close_names("vehicle.pasenger_mass_kg", known) == ["vehicle.passenger_mass_kg"]
    assert close_names("pasenger_mass_kg", known) == ["vehicle.passenger_mass_kg"]
    assert did_you_mean("zzz", known) == "" and did_you_mean("vehicle.mas_kg", known) == \
        " (did you mean 'vehicle.mass_kg'?)"


def test_a_misspelt_vehicle_field_suggests_the_field_meant(tmp_path):
    from ebus_mc.params import ParameterError, load_params

    bad = tmp_path / "bus.toml"
    bad.write_text('[vehicle]\npasenger_mass_kg = { value = 70.0, unit = "kg", source = "test" }\n')
    with pytest.raises(ParameterError, match=r"did you mean 'vehicle\.passenger_mass_kg'"):
        load_params(bad)
    with pytest.raises(ParameterError, match=r"did you mean 'vehicle\.mass_kg'"):
        load_params(overrides={"vehicle.mas_kg": 1.0})
    with pytest.raises(ParameterError, match=r"did you mean 'ztbus-19m'"):
        load_params(vehicle="ztbus-19n")


def test_misspelt_cycle_spec_block_preset_and_mission_names_suggest_the_closest():
    from ebus_mc.sizing.blocks import BlockError, resolve_block
    from ebus_mc.cycles.core import CycleError
    from ebus_mc.cycles.io import resolve
    from ebus_mc.cycles.synth.presets import preset
    from ebus_mc.noise.spec import SpecError, resolve_spec

    with pytest.raises(CycleError, match=r"did you mean 'reference'"):
        resolve("referense")
    with pytest.raises(SpecError, match=r"did you mean 'ztbus-zurich'"):
        resolve_spec("ztbus-zurch")
    with pytest.raises(BlockError, match=r"did you mean 'reference-day'"):
        resolve_block("referance-day")
    with pytest.raises(CycleError, match=r"did you mean 'worst'"):
        preset("worts")
