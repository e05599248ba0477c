import numpy as np
import pytest

from ntuhr_faces.synthetic import synthetic_model


@pytest.fixture(scope="session")
def small_model():
    """A FaceModel trained on generated data only (a few seconds, built once)."""
    return synthetic_model(np.random.default_rng(7))
