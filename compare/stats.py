"""Every page's statistics, in one module: the Student-t interval of a mean
(:func:`mean_ci95`, defined on the floor below rl in :mod:`mfg.runs.intervals`, since the
simulator's evaluation reports it too), the bootstrap statistics below, the reduction of one
method's AoI against another's and the log-log fit of a power law with its CI.

Statistics over training seeds, as the field now reports them (Agarwal et al., "Deep RL at the
edge of the statistical precipice", NeurIPS 2021): the interquartile mean (IQM) of the per-run
scores with a stratified-bootstrap 95% confidence interval, and the probability of improvement
of one method over another, also with a stratified-bootstrap CI.

Scores here are average AoI in seconds, so *lower is better*: "a improves on b" means a's AoI
is below b's. A score matrix has one row per run (training seed) and one column per task
(scenario); the bootstrap resamples runs within each task independently (stratified), which
``scipy.stats.bootstrap`` does when it is given one sample per task with ``paired=False``.

Why scipy and not rliable: rliable 1.2.0 comes as a source distribution only and needs
``arch`` (a compiled econometrics package with statsmodels behind it), pandas, seaborn and
absl-py, for plotting and interval methods we do not use; the two statistics are a few lines
on top of ``scipy.stats`` (``trim_mean`` and ``bootstrap``, already a dependency). The
percentile interval is rliable's default and is used here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from mfg.runs.intervals import mean_ci95

__all__ = ["BOOTSTRAP_RESAMPLES", "CONFIDENCE", "Interval", "LogLogFit", "iqm", "iqm_interval",
           "loglog_fit", "mean_ci95", "mean_interval", "probability_of_improvement",
           "reduction_interval", "stratified_bootstrap", "trimmed_iqm"]

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 2000


@dataclass(frozen=True)
class Interval:
    """A point estimate and its confidence interval."""

    value: float
    low: float
    high: float

    def text(self, digits: int = 2) -> str:
        """``value [low, high]`` with ``digits`` decimals."""
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def _as_matrix(scores: np.ndarray) -> np.ndarray:
    """(runs, tasks) float matrix; a 1-D array is one task."""
    m = np.asarray(scores, dtype=float)
    if m.ndim == 1:
        m = m[:, None]
    if m.ndim != 2 or m.shape[0] < 1 or m.shape[1] < 1:
        raise ValueError(f"scores must be (runs, tasks), got shape {np.shape(scores)}")
    return m


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% of all run × task scores (25% trimmed
    from each end, as rliable's ``aggregate_iqm``)."""
    return float(trimmed_iqm(_as_matrix(scores).reshape(-1)))



def trimmed_iqm(x: np.ndarray) -> np.ndarray:
    """The IQM over the last axis (batched over the leading ones): 25% trimmed each end."""
    return stats.trim_mean(x, 0.25, axis=-1)


def stratified_bootstrap(statistic, samples: list[np.ndarray], seed: int) -> tuple[float, float]:
    """Percentile CI of ``statistic(*samples)``, each sample resampled on its own (strata). A
    sample of one run (or of equal values) resamples to itself, so it is held fixed.

    ``statistic`` reads each sample along its last axis and broadcasts over leading axes: it is
    called on whole batches of resamples at once (scipy's ``vectorized=True``; the same
    resamples as one call per resample, about 100x faster)."""
    varies = [k for k, s in enumerate(samples) if len(s) >= 2 and np.ptp(s) > 0.0]
    if not varies:
        value = float(statistic(*samples))  # nothing to resample: the interval is a point
        return value, value

    def on_resampled(*resampled: np.ndarray, axis: int = -1) -> np.ndarray:
        batch = resampled[0].shape[:-1]
        full = [np.broadcast_to(s, batch + s.shape) for s in samples]
        for k, r in zip(varies, resampled, strict=True):
            full[k] = r
        return statistic(*full)

    res = stats.bootstrap([samples[k] for k in varies], on_resampled,
                          n_resamples=BOOTSTRAP_RESAMPLES, paired=False, vectorized=True,
                          confidence_level=CONFIDENCE, method="percentile",
                          rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _runs_by_tasks(cols: tuple[np.ndarray, ...]) -> np.ndarray:
    """Columns (..., runs) of each task -> (..., runs * tasks), every run x task score."""
    x = np.stack(cols, axis=-1)
    return x.reshape(x.shape[:-2] + (-1,))


def iqm_interval(scores: np.ndarray, seed: int = 0) -> Interval:
    """IQM over runs and tasks with its stratified-bootstrap 95% CI (runs resampled within
    each task)."""
    m = _as_matrix(scores)
    columns = [m[:, k] for k in range(m.shape[1])]
    low, high = stratified_bootstrap(lambda *c: trimmed_iqm(_runs_by_tasks(c)), columns, seed)
    return Interval(iqm(m), low, high)


def mean_interval(scores: np.ndarray, seed: int = 0) -> Interval:
    """Mean over runs and tasks with its stratified-bootstrap 95% CI."""
    m = _as_matrix(scores)
    columns = [m[:, k] for k in range(m.shape[1])]
    low, high = stratified_bootstrap(lambda *c: np.mean(_runs_by_tasks(c), axis=-1), columns,
                                     seed)
    return Interval(float(m.mean()), low, high)


def _improvement(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P(a run of a scores below a run of b) on one task, ties counted half (the Mann–Whitney
    U statistic over all pairs of runs, divided by the number of pairs); runs on the last
    axis, batched over the leading ones."""
    below = (a[..., :, None] < b[..., None, :]).mean(axis=(-2, -1))
    ties = (a[..., :, None] == b[..., None, :]).mean(axis=(-2, -1))
    return below + 0.5 * ties


def probability_of_improvement(a: np.ndarray, b: np.ndarray, seed: int = 0) -> Interval:
    """P(a improves on b) = mean over tasks of P(a's AoI < b's AoI) between independent runs,
    with a stratified-bootstrap 95% CI (each method's runs resampled within each task)."""
    ma, mb = _as_matrix(a), _as_matrix(b)
    if ma.shape[1] != mb.shape[1]:
        raise ValueError(f"a and b must have the same tasks: {ma.shape[1]} != {mb.shape[1]}")
    tasks = ma.shape[1]
    samples = [ma[:, k] for k in range(tasks)] + [mb[:, k] for k in range(tasks)]

    def statistic(*cols: np.ndarray) -> np.ndarray:
        return np.mean([_improvement(cols[k], cols[tasks + k]) for k in range(tasks)], axis=0)

    low, high = stratified_bootstrap(statistic, samples, seed)
    return Interval(float(statistic(*samples)), low, high)


def reduction_interval(a: np.ndarray, b: np.ndarray, seed: int = 0) -> Interval:
    """1 − IQM(a)/IQM(b) over seeds, stratified bootstrap 95% CI (both resampled)."""
    def statistic(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 1.0 - trimmed_iqm(x) / trimmed_iqm(y)

    x, y = np.ravel(a), np.ravel(b)
    low, high = stratified_bootstrap(statistic, [x, y], seed)
    return Interval(float(statistic(x, y)), low, high)


@dataclass(frozen=True)
class LogLogFit:
    """log y = intercept + slope · log x by least squares, with the 95% Student-t half-width of
    the slope on n − 2 degrees of freedom (nan for two points) and the fit's r²."""

    slope: float
    slope_ci95: float
    intercept: float
    points: int
    r2: float


def loglog_fit(x: np.ndarray, y: np.ndarray) -> LogLogFit:
    """The power law y ∝ x^slope through positive (x, y): the convergence orders and the
    finite-swarm gaps of the pages (compare/evaluation/consistency.py, the certificates)."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    n = len(lx)
    fit = stats.linregress(lx, ly)
    half = float(stats.t.ppf(1 - (1 - CONFIDENCE) / 2, n - 2) * fit.stderr) if n > 2 else math.nan
    return LogLogFit(float(fit.slope), half, float(fit.intercept), n, float(fit.rvalue ** 2))
