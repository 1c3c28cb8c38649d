"""Issue 22's training-cost changes that change no number: glibc's malloc kept from returning
every large temporary to the system (``rl.train_run.keep_freed_memory``)."""

import ctypes.util
import resource

import numpy as np
import pytest

from rl.train_run import keep_freed_memory


def _faults_of_temporaries(n: int = 10) -> int:
    """Minor page faults of n rounds of four 16 MB temporaries alive together, then freed
    (as one slot's or minibatch's arrays are): by default glibc returns the heap's free top
    once it passes twice its largest freed mapping, so each round faults it in again."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(n):
        temporaries = [np.ones(2 * 2**20) for _ in range(4)]
        del temporaries
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@pytest.mark.skipif(ctypes.util.find_library("c") is None, reason="no C library to tune")
def test_freed_temporaries_are_reused_instead_of_faulted_in_again():
    assert keep_freed_memory()
    _faults_of_temporaries(2)  # the heap grows once
    # A round faulted in afresh is 4 x 4096 pages; memory kept for reuse faults none.
    assert _faults_of_temporaries() < 4096
