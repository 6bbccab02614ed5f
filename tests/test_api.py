"""The public API at the package root, and the README's notebook example run as written."""

import re
import tomllib
from pathlib import Path

import pytest

import ebus_mc

README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_example() -> str:
    text = README.read_text()
    m = re.search(r"## Python API.*?```python\n(.*?)```", text, flags=re.S)
    assert m, "README.md has a '## Python API' section with a python code block"
    return m.group(1)


def test_readme_example_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(_readme_example(), "README.md (Python API)", "exec"), namespace)
    run, result = namespace["run"], namespace["result"]
    assert run.status == "ok" and run.cycle_synthesized
    assert 0.3 < run.scalars["energy_per_km_kwh"] < 2.0
    assert len(run.trace) > 1000
    assert result.summary["n"] == len(result.samples)
    again = ebus_mc.load_sweep(result.folder)
    assert again.summary == result.summary


def test_simulate_by_name_matches_the_library_run():
    from ebus_mc import model
    from ebus_mc.cycles.io import load_cycle
    from ebus_mc.params import load_params

    by_name = ebus_mc.simulate("best", overrides={"vehicle.mass_kg": 15000.0}, trace=False)
    scalars, _ = model.run(load_cycle("best"), load_params(overrides={"vehicle.mass_kg": 15000.0}))
    assert by_name.scalars == scalars
    assert by_name.trace is None
    assert by_name.to_dict()["status"] == by_name.status


def test_bad_names_raise_the_library_errors(tmp_path):
    from ebus_mc.cycles.core import CycleError
    from ebus_mc.params import ParameterError

    with pytest.raises((CycleError, FileNotFoundError)):
        ebus_mc.simulate("no-such-cycle")
    with pytest.raises(ParameterError):
        ebus_mc.simulate("best", overrides={"vehicle.no_such_field": 1.0})
    with pytest.raises(FileNotFoundError, match="samples.parquet"):
        ebus_mc.load_sweep(tmp_path)


def test_the_root_is_the_face():
    """``ebus_mc.sweep`` is the API's function (no module of that name at the root), the library sweep lives in
    ``runs.sweep``, and ``dir(ebus_mc)`` lists exactly the public names."""
    import types

    from ebus_mc import api
    from ebus_mc.runs.sweep import sweep as library_sweep

    assert isinstance(ebus_mc.sweep, types.FunctionType) and ebus_mc.sweep is api.sweep
    assert callable(library_sweep) and library_sweep is not ebus_mc.sweep
    assert dir(ebus_mc) == sorted(ebus_mc.__all__)
    assert {"simulate", "sweep", "load_sweep", "SimulationResult", "SweepResult"} <= set(dir(ebus_mc))
    for name in ebus_mc.__all__:
        assert getattr(ebus_mc, name) is not None
    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert ebus_mc.__version__ == pyproject["project"]["version"]
