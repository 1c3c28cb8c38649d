import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _numpy_errors_raise():
    """Every floating-point warning is a bug in numerical code: make it an error in tests."""
    old = np.seterr(all="raise")
    yield
    np.seterr(**old)
