import numpy as np
import pytest

import sdf_fracture as sf


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    """All tests share one Taichi CPU runtime (kernels compile once per structure)."""
    sf.init("cpu")
    yield


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
