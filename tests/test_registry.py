"""One resolver for every named input (ebus_mc.registry): path, then EBUS_MC_<KIND>_DIR, then the package copy,
and one error text listing what exists, for cycles, specs, vehicles, blocks and networks alike."""

import pytest

from ebus_mc import registry
from ebus_mc.cycles.core import CycleError
from ebus_mc.cycles.io import load_cycle
from ebus_mc.noise.spec import SpecError, load_spec
from ebus_mc.params import ParameterError, load_vehicle
from ebus_mc.sizing.blocks import BlockError, load_block

LOADERS = {"cycle": (load_cycle, CycleError), "spec": (load_spec, SpecError),
           "vehicle": (load_vehicle, ParameterError), "block": (load_block, BlockError)}
BUILT_IN = {"cycle": "reference", "spec": "paper-2018", "vehicle": "ztbus-19m", "block": "reference-day"}


@pytest.mark.parametrize("kind", sorted(LOADERS))
def test_every_kind_follows_the_same_order_and_error(kind, tmp_path, monkeypatch):
    load, error = LOADERS[kind]
    k = registry.KINDS[kind]
    builtin = registry.available(kind)[BUILT_IN[kind]]
    assert registry.resolve(kind, BUILT_IN[kind]) == builtin
    assert registry.resolve(kind, builtin) == builtin                       # 1. a path is used as it is
    # 2. a folder of the environment variable comes before the package copy, for a new name and a shadowed one
    mine = tmp_path / f"mine{k.suffixes[0]}"
    mine.write_bytes(builtin.read_bytes())
    (tmp_path / f"{BUILT_IN[kind]}{k.suffixes[0]}").write_bytes(builtin.read_bytes())
    monkeypatch.setenv(k.env, str(tmp_path))
    assert registry.resolve(kind, "mine") == mine
    assert registry.search_folders(kind)[0] == tmp_path
    assert registry.resolve(kind, BUILT_IN[kind]) == tmp_path / f"{BUILT_IN[kind]}{k.suffixes[0]}"
    load("mine")                                                             # the loader resolves the same way
    # 3. nothing matches: one text for every kind, naming the kind, listing the built-ins and the folders
    with pytest.raises(error) as info:
        load("no-such-name")
    msg = str(info.value)
    assert msg.startswith(f"{k.label} 'no-such-name': not a file and not a built-in {k.label} (built-ins: ")
    assert "mine" in msg and BUILT_IN[kind] in msg and str(tmp_path) in msg and "\n" not in msg
    with pytest.raises(error, match=f"^{k.label} file .*missing{k.suffixes[0]}: not found$"):
        load(str(tmp_path / f"missing{k.suffixes[0]}"))


def test_the_paper_bus_is_built_in_under_its_name_and_cannot_be_shadowed(tmp_path, monkeypatch):
    (tmp_path / "paper-2018.toml").write_text("not a vehicle")
    monkeypatch.setenv("EBUS_MC_VEHICLES_DIR", str(tmp_path))
    assert registry.resolve("vehicle", "paper-2018").as_posix().endswith("ebus_mc/data/nominal.toml")


def test_a_network_is_a_feed_file_or_an_unpacked_folder(tmp_path, monkeypatch):
    (tmp_path / "zurich").mkdir()
    (tmp_path / "geneva.zip").write_bytes(b"PK")
    (tmp_path / "notes.txt").write_text("not a feed")
    monkeypatch.setenv("EBUS_MC_NETWORKS_DIR", str(tmp_path))
    assert {"zurich", "geneva"} <= set(registry.available("network"))
    assert "notes" not in registry.available("network")
    assert registry.resolve("network", "zurich") == tmp_path / "zurich"
    assert registry.resolve("network", tmp_path / "zurich") == tmp_path / "zurich"
    with pytest.raises(LookupError, match=r"network 'bern': not a file and not a built-in network \(built-ins: "
                                          r"geneva, zurich"):
        registry.resolve("network", "bern")
