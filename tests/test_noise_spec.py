"""Noise spec loading and validation: every bad spec names file, factor, field and value."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ebus_mc.noise import spec as spec_mod
from ebus_mc.noise.spec import SpecError, load_spec
from ebus_mc.params import load_params

TABLE4_TOLERANCE = {
    "motor.stator_resistance_ohm", "motor.inductance_h", "motor.magnet_flux_vs", "battery.cell_capacitance_f",
    "battery.cell_capacity_ah",
}
TABLE4_EXTENSIVE = {
    "vehicle.mass_kg", "environment.headwind_mps", "environment.ambient_temperature_c", "battery.temperature_c",
    "battery.cells_parallel", "battery.initial_soc", "vehicle.rolling_resistance", "battery.cell_resistance_ohm",
    "battery.age_cycles", "auxiliary.scale",
}

GOOD_FACTOR = """
[factors.motor_resistance]
kind = "tolerance"
target = "motor.stator_resistance_ohm"
mode = "relative"
distribution = "truncnormal"
mean = 1.0
sigma = 0.1
clip_sigmas = 3.0
why = "test"
"""


def write_spec(tmp_path: Path, body: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


def factor_block(name: str, **fields) -> str:
    lines = [f"[factors.{name}]"]
    for key, value in fields.items():
        lines.append(f"{key} = {json.dumps(value)}")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------- the default

def test_default_spec_is_table4():
    spec = load_spec("paper-2018")
    by_kind = {k: {f.target for f in spec.factors if f.kind == k} for k in ("tolerance", "extensive")}
    assert by_kind["tolerance"] == TABLE4_TOLERANCE
    assert by_kind["extensive"] == TABLE4_EXTENSIVE
    assert not spec.has_mission
    assert spec == load_spec()  # the default name
    for f in spec.factors:
        assert len(f.why) > 40, f"factor {f.name} lacks a justification"
        if f.kind == "tolerance":
            # "+-10 % normal" read as sigma = 10 % of nominal, cut at 3 sigma
            d = f.dist
            assert f.mode == "relative" and (d.mean, d.sigma) == (1.0, 0.10)
            assert (d.lower, d.upper) == pytest.approx((0.7, 1.3))


def test_load_by_name_path_and_env(tmp_path, monkeypatch):
    repo_spec = Path(spec_mod.__file__).resolve().parents[3] / "noise_specs" / "paper-2018.toml"
    assert load_spec(repo_spec).factor_names == load_spec("paper-2018").factor_names
    write_spec(tmp_path, GOOD_FACTOR, "mine.toml")
    monkeypatch.setenv("EBUS_MC_SPECS_DIR", str(tmp_path))
    spec = load_spec("mine")
    assert spec.name == "mine" and spec.factor_names == ["motor_resistance"]
    assert "mine" in spec_mod.available_specs()
    with pytest.raises(SpecError, match="no-such-spec.*not a built-in noise spec.*built-ins: .*paper-2018"):
        load_spec("no-such-spec")


def test_spec_files_are_all_valid():
    folder = Path(spec_mod.__file__).resolve().parents[3] / "noise_specs"
    names = sorted(p.stem for p in folder.glob("*.toml"))
    assert "paper-2018" in names
    for name in names:
        spec = load_spec(name)
        assert spec.d >= 1
        json.dumps(spec.to_dict())  # manifests need JSON


# --------------------------------------------------------------- bad specs

BAD_CASES = {
    # id: (factor block, factor name, field, value as it must appear in the message)
    "unknown target": (factor_block("r", kind="tolerance", target="motor.resistance", mode="relative",
                                    distribution="uniform", lower=0.9, upper=1.1, why="x"),
                       "r", "target", "'motor.resistance'"),
    "unknown field": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm", mode="relative",
                                   distribution="normal", mean=1.0, sigmaa=0.1, why="x"),
                      "r", "sigmaa", "0.1"),
    "negative sigma": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm", mode="relative",
                                    distribution="truncnormal", mean=1.0, sigma=-0.1, lower=0.5, upper=1.5,
                                    why="x"),
                       "r", "sigma", "-0.1"),
    "lower > upper": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm", mode="relative",
                                   distribution="uniform", lower=1.2, upper=0.8, why="x"),
                      "r", "lower", "1.2"),
    "lower > upper truncnormal": (factor_block("t", kind="extensive", target="battery.temperature_c",
                                               mode="absolute", distribution="truncnormal", mean=20.0, sigma=5.0,
                                               lower=30.0, upper=10.0, why="x"),
                                  "t", "lower", "30.0"),
    "weights do not sum to 1": (factor_block("x2", kind="extensive", target="battery.cells_parallel",
                                             mode="absolute", distribution="discrete", values=[1.0, 2.0],
                                             weights=[0.5, 0.4], why="x"),
                                "x2", "weights", "[0.5, 0.4]"),
    "discrete value out of range": (factor_block("x2", kind="extensive", target="battery.cells_parallel",
                                                 mode="absolute", distribution="discrete", values=[0.0, 2.0],
                                                 weights=[0.5, 0.5], why="x"),
                                    "x2", "values", "0.0"),
    "discrete value not an integer": (factor_block("x2", kind="extensive", target="battery.cells_parallel",
                                                   mode="absolute", distribution="discrete", values=[1.5, 2.0],
                                                   weights=[0.5, 0.5], why="x"),
                                      "x2", "values", "1.5"),
    "continuous on an integer parameter": (factor_block("x2", kind="extensive", target="battery.cells_parallel",
                                                        mode="absolute", distribution="uniform", lower=1.0,
                                                        upper=3.0, why="x"),
                                           "x2", "distribution", "'uniform'"),
    "discrete soc above 1": (factor_block("soc", kind="extensive", target="battery.initial_soc", mode="absolute",
                                          distribution="discrete", values=[0.8, 1.2], weights=[0.5, 0.5], why="x"),
                             "soc", "values", "1.2"),
    "soc upper above 1": (factor_block("soc", kind="extensive", target="battery.initial_soc", mode="absolute",
                                       distribution="truncnormal", mean=0.9, sigma=0.1, lower=0.5, upper=1.1,
                                       why="x"),
                          "soc", "upper", "1.1"),
    "soc of zero": (factor_block("soc", kind="extensive", target="battery.initial_soc", mode="absolute",
                                 distribution="uniform", lower=0.0, upper=0.9, why="x"),
                    "soc", "lower", "0.0"),
    "implausible temperature": (factor_block("ta", kind="extensive", target="environment.ambient_temperature_c",
                                             mode="absolute", distribution="uniform", lower=-80.0, upper=20.0,
                                             why="x"),
                                "ta", "lower", "-80.0"),
    "unbounded normal on a positive parameter": (factor_block("m", kind="extensive", target="vehicle.mass_kg",
                                                              mode="absolute", distribution="normal",
                                                              mean=13000.0, sigma=500.0, why="x"),
                                                 "m", "distribution", "'normal'"),
    "relative factor reaching zero": (factor_block("fr", kind="extensive", target="vehicle.rolling_resistance",
                                                   mode="relative", distribution="uniform", lower=-0.5, upper=1.5,
                                                   why="x"),
                                      "fr", "lower", "-0.5"),
    "battery age beyond f1 = 0": (factor_block("age", kind="extensive", target="battery.age_cycles",
                                               mode="absolute", distribution="uniform", lower=0.0, upper=20000.0,
                                               why="x"),
                                  "age", "upper", "20000.0"),
    "unknown distribution": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm",
                                          mode="relative", distribution="gamma", shape=2.0, why="x"),
                             "r", "distribution", "'gamma'"),
    "unknown kind": (factor_block("r", kind="wear", target="motor.stator_resistance_ohm", mode="relative",
                                  distribution="uniform", lower=0.9, upper=1.1, why="x"),
                     "r", "kind", "'wear'"),
    "unknown mode": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm", mode="scaled",
                                  distribution="uniform", lower=0.9, upper=1.1, why="x"),
                     "r", "mode", "'scaled'"),
    "missing mode": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm",
                                  distribution="uniform", lower=0.9, upper=1.1, why="x"),
                     "r", "mode", "None"),
    "missing why": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm", mode="relative",
                                 distribution="uniform", lower=0.9, upper=1.1),
                    "r", "why", "None"),
    "relative with a unit": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm",
                                          mode="relative", distribution="uniform", lower=0.9, upper=1.1,
                                          unit="ohm", why="x"),
                             "r", "unit", "'ohm'"),
    "absolute in the wrong unit": (factor_block("ta", kind="extensive", target="environment.ambient_temperature_c",
                                                mode="absolute", distribution="uniform", lower=20.0, upper=80.0,
                                                unit="degF", why="x"),
                                   "ta", "unit", "'degF'"),
    "relative on a zero nominal": (factor_block("wind", kind="extensive", target="environment.headwind_mps",
                                                mode="relative", distribution="uniform", lower=0.5, upper=1.5,
                                                why="x"),
                                   "wind", "mode", "'relative'"),
    "array parameter": (factor_block("eff", kind="tolerance", target="inverter.efficiency", mode="relative",
                                     distribution="uniform", lower=0.9, upper=1.0, why="x"),
                        "eff", "target", "'inverter.efficiency'"),
    "mission target, wrong kind": (factor_block("stops", kind="extensive", target="mission.stops_per_km",
                                                distribution="uniform", lower=1.0, upper=2.0, why="x"),
                                   "stops", "kind", "'extensive'"),
    "unknown mission field": (factor_block("foo", kind="mission", target="mission.no_such_field",
                                           distribution="uniform", lower=1.0, upper=2.0, why="x"),
                              "foo", "target", "'mission.no_such_field'"),
    "mission value out of range": (factor_block("stops", kind="mission", target="mission.stops_per_km",
                                                distribution="uniform", lower=-1.0, upper=2.0, why="x"),
                                   "stops", "lower", "-1.0"),
    "string where a number belongs": (factor_block("r", kind="tolerance", target="motor.stator_resistance_ohm",
                                                   mode="relative", distribution="uniform", lower="0.9", upper=1.1,
                                                   why="x"),
                                      "r", "lower", "'0.9'"),
    "lognormal with negative lower": (factor_block("aux", kind="extensive", target="auxiliary.scale",
                                                   mode="relative", distribution="lognormal", median=1.0,
                                                   sigma_log=0.2, lower=-1.0, upper=2.0, why="x"),
                                      "aux", "lower", "-1.0"),
    "truncnormal without bounds": (factor_block("t", kind="extensive", target="battery.temperature_c",
                                                mode="absolute", distribution="truncnormal", mean=20.0, sigma=5.0,
                                                why="x"),
                                   "t", "distribution", "'truncnormal'"),
    "empirical file missing": (factor_block("ta", kind="extensive", target="environment.ambient_temperature_c",
                                            mode="absolute", distribution="empirical", file="nowhere.csv",
                                            column="t", why="x"),
                               "ta", "file", "'nowhere.csv'"),
    "empirical column missing": (factor_block("ta", kind="extensive", target="environment.ambient_temperature_c",
                                              mode="absolute", distribution="empirical", file="temps.csv",
                                              column="temperature", why="x"),
                                 "ta", "column", "'temperature'"),
    "empirical values out of range": (factor_block("ta", kind="extensive", target="environment.ambient_temperature_c",
                                                   mode="absolute", distribution="empirical", file="temps.csv",
                                                   column="kelvin", why="x"),
                                      "ta", "column", "'kelvin'"),
    "empirical non-numeric cell": (factor_block("ta", kind="extensive", target="environment.ambient_temperature_c",
                                                mode="absolute", distribution="empirical", file="temps.csv",
                                                column="note", why="x"),
                                   "ta", "column", "'note'"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_spec_names_file_factor_field_value(tmp_path, case):
    block, factor, field, value = BAD_CASES[case]
    (tmp_path / "temps.csv").write_text("t,kelvin,note\n1.0,274.15,a\n5.0,278.15,b\n-3.0,270.15,3\n")
    path = write_spec(tmp_path, block)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    msg = str(info.value)
    assert str(path.resolve()) in msg, msg
    assert f"factor '{factor}'" in msg, msg
    assert f"field '{field}'" in msg, msg
    assert f"= {value}" in msg, msg


def test_duplicate_target_is_refused(tmp_path):
    body = GOOD_FACTOR + GOOD_FACTOR.replace("[factors.motor_resistance]", "[factors.rs_again]")
    with pytest.raises(SpecError, match=r"factor 'rs_again': field 'target' = 'motor.stator_resistance_ohm'.*"
                                        r"already varied by factor 'motor_resistance'"):
        load_spec(write_spec(tmp_path, body))


@pytest.mark.parametrize("body, pattern", [
    ("[meta]\nauthor = 'me'\n" + GOOD_FACTOR, r"\[meta\]: unknown field 'author' = 'me'"),
    ("[params]\nx = 1\n" + GOOD_FACTOR, r"unknown section \[params\]"),
    ("[meta]\nname = 'empty'\n", r"no \[factors.NAME\]"),
    ("[factors.Bad-Name]\nkind = 'tolerance'\n", r"factor 'Bad-Name': the name must be"),
    ("[factors.status]\nkind = 'tolerance'\n", r"factor 'status'"),
    ("[factors\nbroken", r"not valid TOML"),
])
def test_bad_spec_structure(tmp_path, body, pattern):
    path = write_spec(tmp_path, body)
    with pytest.raises(SpecError, match=pattern) as info:
        load_spec(path)
    assert str(path.resolve()) in str(info.value)


# --------------------------------------------------------------- extends

def test_extends_replaces_and_adds(tmp_path):
    child = write_spec(tmp_path, """
        [meta]
        name = "tight"
        extends = "paper-2018"

        [factors.motor_resistance]
        kind = "tolerance"
        target = "motor.stator_resistance_ohm"
        mode = "relative"
        distribution = "truncnormal"
        mean = 1.0
        sigma = 0.05
        clip_sigmas = 3.0
        why = "+-10 % read as 2 sigma"

        [factors.drag]
        kind = "tolerance"
        target = "vehicle.drag_coefficient"
        mode = "relative"
        distribution = "uniform"
        lower = 0.9
        upper = 1.1
        why = "test"
        """, "tight.toml")
    parent = load_spec("paper-2018")
    spec = load_spec(child)
    assert spec.name == "tight"
    assert spec.factor_names == parent.factor_names + ["drag"]
    assert spec.factor("motor_resistance").dist.sigma == 0.05
    assert spec.factor("payload") == parent.factor("payload")
    assert [Path(p).name for p, _ in spec.files] == ["tight.toml", "paper-2018.toml"]


def test_extends_cycle_is_refused(tmp_path):
    write_spec(tmp_path, "[meta]\nextends = 'b'\n" + GOOD_FACTOR, "a.toml")
    write_spec(tmp_path, "[meta]\nextends = 'a'\n" + GOOD_FACTOR, "b.toml")
    with pytest.raises(SpecError, match="cycle"):
        load_spec(tmp_path / "a.toml")


# --------------------------------------------------------------- Spec methods

def test_nominal_row_and_quantile_row():
    spec = load_spec("paper-2018")
    params = load_params(overrides={"battery.initial_soc": 0.8, "environment.ambient_temperature_c": -5.0})
    row = spec.nominal_row(params)
    assert row["motor_resistance"] == 1.0 and row["aux_power"] == 1.0  # relative
    assert row["payload"] == pytest.approx(12400.0)                    # absolute: the bus's own mass
    assert row["initial_soc"] == pytest.approx(0.8)                     # absolute: the given params
    assert row["ambient_temperature"] == pytest.approx(-5.0)
    assert spec.nominal_row()["initial_soc"] == pytest.approx(0.89)    # nominal.toml when params is None

    q = spec.quantile_row("ambient_temperature", 0.95, params)
    f = spec.factor("ambient_temperature")
    assert q["ambient_temperature"] == pytest.approx(float(f.ppf(np.array([0.95]))[0]))
    assert {k: v for k, v in q.items() if k != "ambient_temperature"} == \
        {k: v for k, v in row.items() if k != "ambient_temperature"}

    lh = spec.lows_highs((0.05, 0.95))
    lo, hi = lh["battery_age"]
    assert (lo, hi) == pytest.approx((150.0, 2850.0))  # uniform [0, 3000]
    assert lh["cells_parallel"] == (2.0, 2.0)           # 98 % at 2 strings


def test_additive_mode(tmp_path):
    path = write_spec(tmp_path, factor_block("passengers", kind="extensive", target="vehicle.mass_kg",
                                             mode="additive", distribution="uniform", lower=0.0, upper=6750.0,
                                             unit="kg", why="passengers on top of an empty bus"))
    spec = load_spec(path)
    params = load_params(overrides={"vehicle.mass_kg": 11500.0})
    assert spec.nominal_row(params) == {"passengers": 0.0}
    with pytest.raises(SpecError, match=r"field 'upper' = 40000.0: lets vehicle.mass_kg reach 52400"):
        load_spec(write_spec(tmp_path, factor_block("passengers", kind="extensive", target="vehicle.mass_kg",
                                                    mode="additive", distribution="uniform", lower=0.0,
                                                    upper=40000.0, why="x"), "too_heavy.toml"))


def test_ppf_checks_its_input():
    spec = load_spec("paper-2018")
    with pytest.raises(ValueError, match=r"shape \(n, 15\)"):
        spec.ppf(np.full((4, 3), 0.5))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        spec.ppf(np.full((4, 15), 1.5))
    table = spec.ppf(np.full((3, 15), 0.5))
    assert list(table.columns) == spec.factor_names and len(table) == 3


def test_empirical_is_the_data_quantile(tmp_path):
    rng = np.random.default_rng(3)
    data = rng.normal(6.0, 8.0, 500).round(2)
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "temps.csv").write_text("hour,temp_c\n" + "".join(f"{i},{x}\n" for i, x in enumerate(data)))
    path = write_spec(tmp_path, factor_block("ta", kind="extensive", target="environment.ambient_temperature_c",
                                             mode="absolute", distribution="empirical", file="data/temps.csv",
                                             column="temp_c", unit="degC", why="hourly temperatures"))
    spec = load_spec(path)
    u = np.array([1e-6, 0.1, 0.5, 0.9, 1 - 1e-6])
    np.testing.assert_allclose(spec.ppf(u[:, None])["ta"], np.quantile(data, u))
    assert spec.factor("ta").dist.support() == (data.min(), data.max())
    mean, std = spec.moments()["ta"]
    assert mean == pytest.approx(data.mean(), abs=0.05) and std == pytest.approx(data.std(), rel=0.02)
    d = spec.to_dict()["factors"]["ta"]
    assert d["file"] == "data/temps.csv" and len(d["sha256"]) == 64


# --------------------------------------------------------------- driving style of the mission spec

#: validation-route-facts.md: the eleven measured line-11 trips (the validation trace and ten others).
MEASURED_SPREAD = {"mean_accel_mps2": (0.48, 0.66), "mean_decel_mps2": (0.49, 0.68), "rpa_mps2": (0.145, 0.26)}
#: The synthesizer holds one trip's statistics to 10 % (the reference against the validation trace,
#: tests/test_cycles_stats.py): the factor extremes are held to the same, on the median of three seeds
#: (at fixed factors one seed's mean deceleration alone scatters by up to +40 %).
SPREAD_TOL = 0.10
SEEDS = (11, 12, 13)


def _median_stat(spec, ends: dict, key: str) -> float:
    import pandas as pd

    from ebus_mc.cycles.stats import cycle_stats
    from ebus_mc.noise.apply import mission_cycles

    row = spec.nominal_row()
    row.update(ends)
    values = [cycle_stats(mission_cycles(pd.DataFrame([row], index=[0]), spec, base_seed=s)[0])[key] for s in SEEDS]
    return float(np.median(values))


def _ends(spec, name):
    return spec.factor(name).dist.support()


@pytest.mark.parametrize("factor, key", [("accel_level", "mean_accel_mps2"), ("decel_level", "mean_decel_mps2")])
def test_mission_style_factors_span_the_measured_day_to_day_spread(factor, key):
    spec = load_spec("paper-2018-missions")
    lo, hi = _ends(spec, factor)
    measured_lo, measured_hi = MEASURED_SPREAD[key]
    assert _median_stat(spec, {factor: lo}, key) <= measured_lo * (1 + SPREAD_TOL)
    assert _median_stat(spec, {factor: hi}, key) >= measured_hi * (1 - SPREAD_TOL)


def test_mission_factors_span_the_measured_rpa():
    # RPA counts the speed-ups per km: it follows the stops (traffic lights, requests) more than the style
    spec = load_spec("paper-2018-missions")
    names = ("accel_level", "decel_level", "stops_per_km")
    low = {n: _ends(spec, n)[0] for n in names}
    high = {n: _ends(spec, n)[1] for n in names}
    measured_lo, measured_hi = MEASURED_SPREAD["rpa_mps2"]
    assert _median_stat(spec, low, "rpa_mps2") <= measured_lo * (1 + SPREAD_TOL)
    assert _median_stat(spec, high, "rpa_mps2") >= measured_hi * (1 - SPREAD_TOL)
    assert _median_stat(spec, {}, "rpa_mps2") == pytest.approx(0.145, rel=SPREAD_TOL)  # nominal: the reference
