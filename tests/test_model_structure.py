"""The model package's contracts: one energy declaration drives the outputs and the balance, the
stepper contract, names accepted where a Cycle is, and no import of the package root."""

import ast
from pathlib import Path

import numpy as np
import pytest

from ebus_mc import model
from ebus_mc.cycles.core import Cycle, flat_grade
from ebus_mc.cycles.io import load_cycle
from ebus_mc.model import energy, outputs
from ebus_mc.params import load_params

MODEL_DIR = Path(model.__file__).resolve().parent


def test_scalar_outputs_follow_the_energy_declaration():
    declared = [t.output for t in model.ENERGY_TERMS if t.output]
    assert [k for k in model.SCALAR_OUTPUTS if k in declared] == declared
    assert len(set(model.SCALAR_OUTPUTS)) == len(model.SCALAR_OUTPUTS)
    assert set(energy.Energies._fields) == {t.name for t in model.ENERGY_TERMS}
    assert {t.balance for t in model.ENERGY_TERMS} <= {-1, 0, 1}


def test_balance_residual_uses_the_declared_signs():
    """A unit of energy booked on a sink without a source shows up as a residual of -1 / gross."""
    zero = {n: np.float32(0.0) for n in energy.ENERGY_NAMES}
    base = energy.Energies(**dict(zero, chem=np.float32(10.0), batt_out=np.float32(10.0), aux=np.float32(10.0)))
    assert float(outputs.balance_residual(base, np.float32(0.0))) == pytest.approx(0.0, abs=1e-7)
    for t in model.ENERGY_TERMS:
        if t.balance < 0 and t.name != "aux":
            bumped = base._replace(**{t.name: getattr(base, t.name) + np.float32(1.0)})
            gross = 10.0 + (1.0 if t.name == "battery_loss" else 0.0)
            assert float(outputs.balance_residual(bumped, np.float32(0.0))) == pytest.approx(-1.0 / gross, rel=1e-6)


def test_the_model_takes_objects_and_the_face_takes_names_and_paths(tmp_path):
    """``model`` reads no file: a name or path is a TypeError there; ``ebus_mc.simulate`` (the face) takes the
    built-in name or the file and gives what the model gives for the Cycle read from it."""
    import ebus_mc

    cfg = model.SimConfig()
    for given in ("reference", tmp_path / "short.csv", 42):
        with pytest.raises(TypeError, match="cycle"):
            model.prepare_inputs(given, cfg)
    by_name = ebus_mc.simulate("reference", trace=False).scalars
    by_cycle, _ = model.run(load_cycle("reference"), load_params())
    assert by_name == by_cycle
    t = np.arange(0.0, 30.1, 0.5)
    v = np.interp(t, [0, 10, 20, 30], [0, 8, 8, 0])
    path = tmp_path / "short.csv"
    path.write_text("time_s,speed_mps\n" + "\n".join(f"{a},{b}" for a, b in zip(t, v)) + "\n")
    from_path = ebus_mc.simulate(str(path), trace=False).scalars
    gx, g = flat_grade()
    from_cycle, _ = model.run(Cycle("short", t, v, gx, g), load_params())
    assert from_path["energy_per_km_kwh"] == pytest.approx(from_cycle["energy_per_km_kwh"], rel=1e-6)


def test_model_package_does_not_import_the_package_root():
    for path in MODEL_DIR.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 2 and node.module is None:
                pytest.fail(f"{path.name}:{node.lineno} imports from the package root")
            if isinstance(node, ast.Import) and any(a.name == "ebus_mc" for a in node.names):
                pytest.fail(f"{path.name}:{node.lineno} imports ebus_mc")


def test_both_steppers_return_a_step_result():
    assert set(model.STEPPERS) == set(model.INTEGRATORS)
    assert "energy" in model.StepResult._fields and "increments" in model.StepResult._fields
