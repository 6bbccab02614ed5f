"""The persistent compilation cache: where it lives, the switch, and what a damaged cache does.

Each case runs a tiny jitted loop in a fresh process (the cache is decided when JAX starts), with the
cache in a temporary folder: the user's own cache is never touched.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ebus_mc import compile_cache

SCRIPT = """
import ebus_mc
import jax, jax.numpy as jnp
from jax import monitoring
seen = []
monitoring.register_event_listener(lambda name, **kw: seen.append(name.rsplit("/", 1)[-1]))
f = jax.jit(lambda x: jax.lax.fori_loop(0, 50, lambda i, c: jnp.sin(c) + 0.5 * c, x))
print(repr(float(f(jnp.arange(8.0))[3])), jax.config.jax_compilation_cache_dir,
      seen.count("cache_hits"), seen.count("cache_misses"))
"""


def _run(cache: str, **env):
    full = {**os.environ, "EBUS_MC_COMPILE_CACHE": cache, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", **env}
    full.pop("JAX_COMPILATION_CACHE_DIR", None)
    res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=full, timeout=300)
    assert res.returncode == 0, res.stderr
    value, folder, hits, misses = res.stdout.split()
    return value, folder, int(hits), int(misses), res.stderr


def test_cache_folder_follows_the_platform_and_the_switch(monkeypatch, tmp_path):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.delenv("EBUS_MC_COMPILE_CACHE", raising=False)
    assert compile_cache.cache_dir() == tmp_path / "xdg" / "ebus-mc" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert compile_cache.cache_dir() == Path.home() / ".cache" / "ebus-mc" / "jax"
    for off in ("0", "off", "False"):
        monkeypatch.setenv("EBUS_MC_COMPILE_CACHE", off)
        assert compile_cache.cache_dir() is None
    monkeypatch.setenv("EBUS_MC_COMPILE_CACHE", str(tmp_path / "mine"))
    assert compile_cache.cache_dir() == tmp_path / "mine"


def test_a_second_process_loads_what_the_first_compiled(tmp_path):
    cache = tmp_path / "cache"
    first = _run(str(cache))
    assert first[1] == str(cache) and first[2] == 0 and first[3] > 0
    assert any(cache.iterdir())
    second = _run(str(cache))
    assert second[0] == first[0]          # the same executable: the same number, bit for bit
    assert second[2] == first[3] and second[3] == 0


def test_a_corrupt_cache_compiles_again_with_a_warning(tmp_path):
    cache = tmp_path / "cache"
    clean = _run(str(cache))
    for f in cache.iterdir():
        f.write_bytes(b"not an executable")
    damaged = _run(str(cache))
    assert damaged[0] == clean[0] and damaged[3] > 0
    assert "Error reading persistent compilation cache entry" in damaged[4]


def test_the_switch_turns_it_off_and_an_unusable_folder_warns(tmp_path):
    off = _run("0")
    assert off[1] == "None" and off[2] == off[3] == 0
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    bad = _run(str(blocker / "jax"))
    assert bad[1] == "None" and "compilation cache off" in bad[4]


EXE_SCRIPT = """
import sys
import ebus_mc
import jax, jax.numpy as jnp
from ebus_mc import compile_cache
f = compile_cache.Executables(jax.jit(lambda x, y: jnp.cumsum(jnp.sin(x) * y)), ("test", 1))
x = jnp.linspace(0.0, 3.0, 64)
print(repr(float(f(x, 2.0)[-1])), repr(float(jax.jit(lambda x, y: jnp.cumsum(jnp.sin(x) * y))(x, 2.0)[-1])))
"""


def _run_exe(cache: str):
    env = {**os.environ, "EBUS_MC_COMPILE_CACHE": cache}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    res = subprocess.run([sys.executable, "-c", EXE_SCRIPT], capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    return res.stdout.split(), res.stderr


def test_executables_are_stored_loaded_and_a_damaged_one_recompiled(tmp_path):
    """A whole executable is written once, loaded by the next process (same number, bit for bit), and a
    damaged file is compiled again with a warning."""
    cache = tmp_path / "cache"
    (ours, plain), _ = _run_exe(str(cache))
    assert ours == plain
    files = list((cache / "executables").glob("*.bin"))
    assert len(files) == 1
    (again, _), err = _run_exe(str(cache))
    assert again == ours and "cannot load" not in err
    files[0].write_bytes(b"damaged")
    (fixed, _), err = _run_exe(str(cache))
    assert fixed == ours and "cannot load the cached executable" in err
    (_, _), _ = _run_exe("0")  # with the cache off it compiles in memory and writes nothing
