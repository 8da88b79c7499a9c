"""Shared test helpers. Tests run with float64 enabled so that float64 paths are exercised;
float32 paths are tested by passing float32 arrays explicitly (x64 mode keeps them float32),
and ``test_x64_off.py`` runs jax's default settings in a subprocess. XLA compiles at its
default optimisation level, as for every user: the suite saves compile time by sharing
compiled programs (the persistent cache below), never by changing the generated code."""

import os

# One compilation cache for the whole session, shared with the subprocesses (the CLI, the
# benchmark scripts, the multi-process runs): the same solver program is compiled once, not once
# per test module (each module drops its compiled programs, below) and once per subprocess.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    _cache = tempfile.mkdtemp(prefix="jaxik-tests-xla-cache-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


#: a worker drops jax's compiled programs after a test module once it holds this much memory
KEEP_PROGRAMS_BELOW = 4 * 2**30


def _resident_bytes():
    """This process's resident memory (Linux ``/proc``), or None where unknown."""
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Keep jax's traced and compiled programs from one test module to the next (modules
    share many: the default solve of the same robots and batch sizes) until the worker holds
    :data:`KEEP_PROGRAMS_BELOW` of memory, then drop them: a whole suite of distinct solver
    configurations and shapes would otherwise keep thousands of executables mapped."""
    yield
    rss = _resident_bytes()
    if rss is None or rss > KEEP_PROGRAMS_BELOW:
        jax.clear_caches()
