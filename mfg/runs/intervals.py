"""The Student-t confidence interval of a mean: the one statistic that the simulator's
evaluation (``rl.evaluate``, ``train-rl``'s summary) and the comparison's pages
(``compare.stats``, which re-exports it beside the bootstrap statistics) both report. It lives on
this floor because rl must not import compare."""

from __future__ import annotations

import math

import numpy as np


def mean_ci95(x: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95% Student-t confidence interval (nan for one sample)."""
    x = np.asarray(x, dtype=float)
    if len(x) < 2:
        return float(x.mean()), math.nan
    # the t quantile from scipy.special (stdtrit is t.ppf's own kernel): importing scipy.stats
    # for it cost every evaluating process 1-3 s
    from scipy.special import stdtrit

    half = stdtrit(len(x) - 1, 0.975) * x.std(ddof=1) / math.sqrt(len(x))
    return float(x.mean()), float(half)
