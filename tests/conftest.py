"""Shared test helpers. Tests run with float64 enabled so that float64 paths are exercised;
float32 paths are tested by passing float32 arrays explicitly (x64 mode keeps them float32)."""

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
