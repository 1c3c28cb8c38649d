import os
import signal

# One BLAS thread: the solver's small matrix-vector products run several times slower with two
# threads on a shared 2-core machine (measured); set before numpy loads, inherited by the
# commands the tests start.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

# The tests send Ctrl-C to themselves and to the commands they start. A test run started in
# the background of a non-interactive shell (``cmd &``) inherits SIGINT ignored, and Python
# then keeps it ignored, in this process and in every child: restore Ctrl-C's usual meaning.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _numpy_errors_raise():
    """Every floating-point warning is a bug in numerical code: make it an error in tests."""
    old = np.seterr(all="raise")
    yield
    np.seterr(**old)
