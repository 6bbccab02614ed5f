"""Vehicle files and the per-field metadata table (params.py)."""

import numpy as np
import pytest

from ebus_mc import params as P


def _paper_file(tmp_path, edit=None, drop=None, add=None):
    """The paper bus written as a whole vehicle file, optionally with one line edited, dropped or added."""
    values, _ = P.vehicle_values("paper-2018")
    path = P.write_vehicle(tmp_path / "bus.toml", values, {k: "test" for k in values})
    lines = path.read_text().splitlines()
    out = []
    for line in lines:
        if drop and line.startswith(drop + " "):
            continue
        if edit and line.startswith(edit[0] + " "):
            line = edit[1]
        out.append(line)
        if add and line == f"[{add[0]}]":
            out.append(add[1])
    path.write_text("\n".join(out) + "\n")
    return path


def test_every_field_has_metadata_and_the_views_follow_it():
    assert set(P.FIELDS) == set(P.field_paths())
    assert P.COUNT_FIELDS == {"battery.cells_series", "battery.cells_parallel", "motor.pole_pairs", "motor.count",
                              "supply.grid_available_default"}
    assert "environment.ambient_temperature_c" in P.TEMPERATURE_FIELDS
    assert "vehicle.mass_kg" in P.POSITIVE_FIELDS
    assert P.ARRAY_FIELDS["inverter.efficiency"] == 2
    for path, info in P.FIELDS.items():
        assert info.kind in P.KINDS and info.doc and info.unit


def test_builtin_units_match_the_table():
    for name in P.builtin_vehicles():
        for row in P.parameter_table(name):
            assert row["unit"] == P.FIELDS[row["name"]].unit, (name, row["name"])
            assert row["source"].strip()


def test_paper_2018_is_the_default_bus():
    a, b = P.load_params(), P.load_vehicle("paper-2018")
    for path in P.field_paths():
        np.testing.assert_array_equal(np.asarray(P.get_path(a, path)), np.asarray(P.get_path(b, path)))


def test_written_vehicle_file_round_trips_and_overrides_apply(tmp_path):
    path = _paper_file(tmp_path)
    p = P.load_params(vehicle=path, overrides={"vehicle.mass_kg": "15000"})
    assert float(p.vehicle.mass_kg) == 15000.0
    assert float(p.vehicle.frontal_area_m2) == pytest.approx(6.2)


@pytest.mark.parametrize("kind, expect", [
    ("missing", "field 'vehicle.tyre_radius_m' is missing"),
    ("unknown", "unknown field 'vehicle.tyre_width_m'"),
    ("negative", "field 'vehicle.mass_kg' = -12400.0 kg must be > 0"),
    ("unit", "field 'vehicle.mass_kg' has unit 't'; this field is in 'kg'"),
    ("nosource", "field 'vehicle.mass_kg' has no 'source'"),
    ("fraction", "field 'vehicle.gear_efficiency' = 1.2 - must be in (0, 1]"),
    ("count", "field 'motor.pole_pairs' = 6.5 must be a whole number"),
])
def test_bad_vehicle_file_names_file_field_and_value(tmp_path, kind, expect):
    if kind == "missing":
        path = _paper_file(tmp_path, drop="tyre_radius_m")
    elif kind == "unknown":
        path = _paper_file(tmp_path, add=("vehicle", 'tyre_width_m = { value = 0.3, unit = "m", source = "x" }'))
    elif kind == "negative":
        path = _paper_file(tmp_path, edit=("mass_kg", 'mass_kg = { value = -12400.0, unit = "kg", source = "x" }'))
    elif kind == "unit":
        path = _paper_file(tmp_path, edit=("mass_kg", 'mass_kg = { value = 12.4, unit = "t", source = "x" }'))
    elif kind == "nosource":
        path = _paper_file(tmp_path, edit=("mass_kg", 'mass_kg = { value = 12400.0, unit = "kg" }'))
    elif kind == "fraction":
        path = _paper_file(tmp_path, edit=("gear_efficiency",
                                           'gear_efficiency = { value = 1.2, unit = "-", source = "x" }'))
    else:
        path = _paper_file(tmp_path, edit=("pole_pairs", 'pole_pairs = { value = 6.5, unit = "-", source = "x" }'))
    with pytest.raises(P.ParameterError) as e:
        P.load_vehicle(path)
    msg = str(e.value)
    assert str(path) in msg and expect in msg and "\n" not in msg


def test_unknown_vehicle_name_lists_the_builtins():
    with pytest.raises(P.ParameterError, match="paper-2018"):
        P.load_vehicle("no-such-bus")
