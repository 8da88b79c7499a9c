"""The persistent compilation cache (:mod:`jaxik.cache`): a second process loads what the first
compiled, a folder that cannot be written leaves the cache off with a warning, and the
default folder follows the environment."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from jaxik import cache

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, numpy as np
    import jaxik
    events = {"hits": 0, "misses": 0}

    def listen(name, **kw):
        if name == "/jax/compilation_cache/cache_hits":
            events["hits"] += 1
        elif name == "/jax/compilation_cache/cache_misses":
            events["misses"] += 1

    jax.monitoring.register_event_listener(listen)
    folder = jaxik.enable_compilation_cache(sys.argv[1], min_compile_time_s=0)
    chain = jaxik.load_robot("puma")
    fk = jax.jit(lambda q: jaxik.fk(chain, q))
    T = np.asarray(fk(np.zeros(6)))
    print(json.dumps(dict(folder=folder, **events)))
""")


def _run(folder):
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(folder)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_the_compiled_program(tmp_path):
    folder = tmp_path / "xla"
    first = _run(folder)
    assert first["folder"] == str(folder) and first["misses"] >= 1 and first["hits"] == 0
    assert any(folder.iterdir())
    second = _run(folder)
    assert second["hits"] >= 1 and second["misses"] == 0


def test_a_read_only_folder_leaves_the_cache_off(tmp_path, monkeypatch):
    """A folder the process may not write (a read-only home; simulated, since the suite may
    run as root, which writes anywhere): a warning, and jax's configuration untouched."""
    import jax
    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setattr(cache.os, "access", lambda path, mode: False)
    with pytest.warns(UserWarning, match="cannot be used"):
        assert cache.enable_compilation_cache(tmp_path / "xla") is None
    assert jax.config.jax_compilation_cache_dir == before


def test_a_folder_that_cannot_be_made_leaves_the_cache_off(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.warns(UserWarning, match="cannot be used"):
        assert cache.enable_compilation_cache(blocker / "xla") is None


def test_the_default_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("JAXIK_CACHE_DIR", str(tmp_path / "mine"))
    assert cache.default_cache_dir() == str(tmp_path / "mine")
    monkeypatch.delenv("JAXIK_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.default_cache_dir() == os.path.join(str(tmp_path / "xdg"), "jaxik", "xla")
    with pytest.raises(ValueError, match="min_compile_time_s"):
        cache.enable_compilation_cache(tmp_path, min_compile_time_s=-1)


def test_the_command_line_keeps_its_programs_by_default(tmp_path):
    """``jaxik solve`` uses the cache in the user's cache folder; ``--no-compile-cache``
    leaves it alone."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env.pop("JAXIK_CACHE_DIR", None)
    env.pop("JAXIK_NO_COMPILE_CACHE", None)
    env["XDG_CACHE_HOME"] = str(tmp_path / "on")
    cmd = [sys.executable, "-m", "jaxik.cli", "solve", "--robot", "puma", "--random", "4"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    folder = tmp_path / "on" / "jaxik" / "xla"
    assert folder.is_dir() and len(list(folder.iterdir())) >= 1
    env["XDG_CACHE_HOME"] = str(tmp_path / "off")
    proc = subprocess.run([sys.executable, "-m", "jaxik.cli", "--no-compile-cache"] + cmd[3:],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not (tmp_path / "off").exists()
