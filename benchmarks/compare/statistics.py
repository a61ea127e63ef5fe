"""
The statistics of the reports: percentile-bootstrap intervals of a mean across seeds (``scipy.stats.bootstrap``),
the interquartile mean (IQM) with stratified-bootstrap intervals across tasks (as ``rliable`` defines them), rolling
means of the episode stream, and the environment steps a run needs to reach a threshold.
"""

from collections.abc import Mapping, Sequence

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 10_000


def bootstrap_mean_interval(
    values: Sequence[float] | np.ndarray,
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
    axis: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """
    Percentile-bootstrap interval of the mean (the thesis's figures' "95 % bootstrapped c.i.").

    :param values: samples (e.g. one value per seed) along ``axis``; other axes are independent columns
    :param confidence: the interval's level
    :param n_resamples: bootstrap resamples
    :param seed: seed of the resampling
    :param axis: the axis of the samples
    :return: ``(low, high)``, of the shape of ``values`` without ``axis``; a single sample or identical samples
        give a zero-width interval at their mean, no sample gives NaN
    """
    data = np.asarray(values, dtype=float)
    data = np.moveaxis(data, axis, 0)
    shape = data.shape[1:]
    low, high = np.full(shape, np.nan), np.full(shape, np.nan)
    if data.shape[0] == 0:
        return low, high
    mean = data.mean(axis=0)
    spread = np.ptp(data, axis=0)
    constant = (spread == 0) | (data.shape[0] == 1)
    low[constant], high[constant] = mean[constant], mean[constant]
    varying = ~constant & np.all(np.isfinite(data), axis=0)
    if data.shape[0] > 1 and np.any(varying):
        result = stats.bootstrap(
            (data[:, varying],),
            np.mean,
            axis=0,
            confidence_level=confidence,
            n_resamples=n_resamples,
            method="percentile",
            rng=np.random.default_rng(seed),
        )
        low[varying], high[varying] = result.confidence_interval.low, result.confidence_interval.high
    return low, high


def iqm(values: Sequence[float] | np.ndarray, axis: int | None = None) -> np.ndarray:
    """
    Interquartile mean: the mean of the middle 50 % of the values (25 % trimmed off each end).

    :param values: the scores
    :param axis: the axis (None: all values)
    :return: the IQM
    """
    return np.asarray(stats.trim_mean(np.asarray(values, dtype=float), 0.25, axis=axis))


def stratified_bootstrap_iqm(
    scores: Mapping[str, Sequence[float]],
    confidence: float = CONFIDENCE,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """
    IQM over all runs of all tasks, with a stratified-bootstrap percentile interval: each resample draws, within
    every task, as many runs as it has, with replacement (the tasks are the strata), and takes the IQM of the lot.

    :param scores: task -> the (normalised) scores of its runs
    :param confidence: the interval's level
    :param n_resamples: bootstrap resamples
    :param seed: seed of the resampling
    :return: ``(iqm, low, high)``
    """
    strata = [np.asarray(values, dtype=float) for values in scores.values() if len(values)]
    if not strata:
        return np.nan, np.nan, np.nan
    rng = np.random.default_rng(seed)
    point = float(iqm(np.concatenate(strata)))
    draws = np.concatenate(
        [stratum[rng.integers(0, len(stratum), size=(n_resamples, len(stratum)))] for stratum in strata], axis=1
    )
    estimates = iqm(draws, axis=1)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(estimates, [alpha, 1 - alpha])
    return point, float(low), float(high)


def rolling_mean(returns: Sequence[float] | np.ndarray, window: int = 100) -> np.ndarray:
    """
    :param returns: the episode returns in order
    :param window: episodes in the window
    :return: mean of the last ``window`` episodes at every episode; NaN before the window is full
    """
    data = np.asarray(returns, dtype=float)
    out = np.full(len(data), np.nan)
    if len(data) >= window:
        cumulative = np.concatenate([[0.0], np.cumsum(data)])
        out[window - 1 :] = (cumulative[window:] - cumulative[:-window]) / window
    return out


def steps_to_threshold(
    timesteps: Sequence[int] | np.ndarray, rolling: Sequence[float] | np.ndarray, threshold: float
) -> float:
    """
    :param timesteps: environment steps at the end of each episode
    :param rolling: the rolling mean at each episode (:func:`rolling_mean`)
    :param threshold: the return to reach
    :return: the steps at the first episode whose rolling mean reaches ``threshold``; NaN if none does
    """
    reached = np.flatnonzero(np.asarray(rolling, dtype=float) >= threshold)
    return float(np.asarray(timesteps)[reached[0]]) if len(reached) else np.nan
