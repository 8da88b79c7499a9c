"""Shared test helpers. Tests run with float64 enabled so that float64 paths are exercised;
float32 paths are tested by passing float32 arrays explicitly (x64 mode keeps them float32)."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop jax's compiled programs after each test module: a whole suite of distinct solver
    configurations and shapes would otherwise keep thousands of executables mapped."""
    yield
    jax.clear_caches()
