import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def model():
    from walkbmi.model import BipedModel

    return BipedModel()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
