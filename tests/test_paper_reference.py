"""The paper's reference numbers live in one data file, each with a unit and a source, and are read from there."""

from pathlib import Path

import pytest

from ebus_mc import paper

SRC = Path(paper.__file__).parent


def _all_entries(node, prefix=""):
    for key, value in node.items():
        if isinstance(value, dict) and "value" in value:
            yield f"{prefix}{key}", value
        elif isinstance(value, dict):
            yield from _all_entries(value, f"{prefix}{key}.")


def _numeric(value) -> bool:
    """A number, or a table of numbers (a list, nested for 2-D, such as Fig 6)."""
    if isinstance(value, list):
        return len(value) > 0 and all(_numeric(v) for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def test_every_entry_has_value_unit_and_source():
    entries = list(_all_entries(paper._table()))
    assert len(entries) > 30
    for name, e in entries:
        assert _numeric(e["value"]), name
        assert str(e.get("unit", "")).strip() and str(e.get("source", "")).strip(), name


def test_readers_agree_with_the_file():
    assert paper.paper_values("energy_per_km_kwh")["nominal measured"] == 0.7009
    best = paper.paper_entries("cycle_inputs.best")
    assert best["mean_speed_kmh"]["source"] == "Table 6"
    keys = [p["key"] for p in paper.real_time_factors()]
    assert keys[0] == "paper" and all(p["rtf"] > 0 for p in paper.real_time_factors())
    # a caller's copy cannot change what the next caller reads
    paper.paper_entries("aux_power_kw")["mean"]["value"] = -1
    assert paper.paper_values("aux_power_kw")["mean"] == 2.6


def test_unknown_section_names_the_file_and_the_sections():
    with pytest.raises(KeyError, match="paper_reference.toml.*no section 'nope'.*energy_per_km_kwh"):
        paper.paper_values("nope")
    with pytest.raises(KeyError, match="holds sections"):
        paper.paper_values("cycle_inputs")


def test_report_and_plots_read_the_data_file():
    pytest.importorskip("matplotlib")
    from ebus_mc import report
    from ebus_mc.report import plots

    assert plots.PAPER_ENERGY_PER_KM_KWH == paper.paper_values("energy_per_km_kwh")
    assert report.PAPER_CYCLE_INPUTS["worst"] == paper.paper_values("cycle_inputs.worst")
    assert report.PAPER_AUX_POWER_KW == paper.paper_values("aux_power_kw")


@pytest.mark.parametrize("number", ["0.7009", "0.7002", "9.72", "39.4", "20.7"])
def test_no_module_keeps_its_own_copy_of_a_paper_number(number):
    holders = [p.relative_to(SRC).as_posix() for p in SRC.rglob("*.py") if p.name != "paper.py" and number in p.read_text(encoding="utf-8")]
    assert holders == [], f"{number} hard-coded in {holders}: read it from data/paper_reference.toml"
