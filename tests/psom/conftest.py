import numpy as np
import pytest


def _curved(s):
    """A smooth, non-polynomial 3-D -> 7-D embedding (s itself plus 4 features)."""
    a, b, c = s[:, 0], s[:, 1], s[:, 2]
    return np.c_[s, np.sin(a + b), np.cos(2 * c) * a, b ** 2 + c, np.exp(0.5 * a * c)]


@pytest.fixture(scope="session")
def curved():
    return _curved
