"""The paper's on-line and off-line statistics (Whiteson and Stone 2006, section 5).

- :func:`moving_average`: the uniform moving average of the reward per episode over the
  last 1,000 episodes (Figure 4).
- :func:`cumulative_reward`: the total reward accrued so far (Figure 5).
- :func:`mean_ci`: mean over runs with a 95% confidence interval from Student's t
  distribution (the figures' error bars).
- :func:`pairwise_ttests`: Student's t-tests (equal variances) between every pair of
  methods, as the paper reports.
- :func:`downsample`: evenly spaced points of long curves, so figures stay small.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import stats

from evalloc import paper


def moving_average(returns: np.ndarray, window: int = paper.MOVING_AVERAGE_WINDOW) -> np.ndarray:
    """Uniform moving average over the last ``window`` episodes, full windows only.

    Entry ``k`` is the mean of ``returns[k : k + window]``, i.e. the average over the
    ``window`` episodes that end at episode ``k + window - 1``; the first
    ``window - 1`` episodes have no full window and get no value (numpy's ``'valid'``
    convention), so every plotted point averages exactly ``window`` episodes as in the
    paper. A run shorter than ``window`` is averaged over its whole length (one point).

    Args:
        returns: (n,) returns of consecutive episodes (or (runs, n): along the last axis).
        window: episodes per average, at least 1.

    Returns:
        (n - window + 1,) averages (the same leading shape for 2-D input).

    Raises:
        ValueError: for a window below 1 or an empty input.
    """
    returns = np.asarray(returns, dtype=np.float64)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    n = returns.shape[-1]
    if n == 0:
        raise ValueError("moving_average needs at least one episode")
    window = min(window, n)
    # A running sum beats np.convolve's O(n * window) on a million episodes; centring
    # first keeps the sum's rounding error at the scale of the deviations.
    centre = returns.mean(axis=-1, keepdims=True)
    csum = np.cumsum(returns - centre, axis=-1)
    zero = np.zeros((*returns.shape[:-1], 1))
    csum = np.concatenate([zero, csum], axis=-1)
    return (csum[..., window:] - csum[..., :-window]) / window + centre


def moving_average_episodes(n: int, window: int = paper.MOVING_AVERAGE_WINDOW) -> np.ndarray:
    """The episode count (1-based) at which each :func:`moving_average` point ends."""
    window = min(window, n)
    return np.arange(window, n + 1)


def cumulative_reward(returns: np.ndarray) -> np.ndarray:
    """Total reward accrued after each episode (Figure 5): ``cumsum(returns)``."""
    return np.cumsum(np.asarray(returns, dtype=np.float64), axis=-1)


@dataclass(frozen=True)
class MeanCI:
    """Mean over runs and the half-width of its confidence interval.

    Attributes:
        mean: the mean over runs (scalar or per point of a curve).
        half_width: the interval is ``mean +- half_width`` (NaN with one run).
        n: the number of runs.
        confidence: the interval's confidence level.
    """

    mean: np.ndarray
    half_width: np.ndarray
    n: int
    confidence: float

    @property
    def low(self) -> np.ndarray:
        return self.mean - self.half_width

    @property
    def high(self) -> np.ndarray:
        return self.mean + self.half_width


def mean_ci(samples: npt.ArrayLike, confidence: float = 0.95) -> MeanCI:
    """Mean and Student-t confidence interval over runs (axis 0).

    ``half_width = t_{(1 + confidence) / 2, n - 1} * s / sqrt(n)`` with ``s`` the sample
    standard deviation (ddof = 1).

    Args:
        samples: (runs,) values or (runs, points) curves.
        confidence: in (0, 1); 0.95 for the paper's 95% intervals.

    Returns:
        The mean and half-width, per point for curves.

    Raises:
        ValueError: for no runs or a confidence outside (0, 1).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    samples = np.asarray(samples, dtype=np.float64)
    n = samples.shape[0]
    if n == 0:
        raise ValueError("mean_ci needs at least one run")
    mean = samples.mean(axis=0)
    if n < 2:
        return MeanCI(mean, np.full_like(mean, np.nan), n, confidence)
    sem = samples.std(axis=0, ddof=1) / np.sqrt(n)
    t = stats.t.ppf(0.5 + confidence / 2.0, df=n - 1)
    return MeanCI(mean, t * sem, n, confidence)


@dataclass(frozen=True)
class TTest:
    """Student's two-sample t-test (equal variances) of method ``a`` against ``b``.

    Attributes:
        a, b: the methods' names.
        mean_a, mean_b: their means (NaN for a method without values).
        t: the t statistic (positive when ``a`` is higher; NaN when undefined).
        df: degrees of freedom, ``n_a + n_b - 2``.
        p: the two-sided p-value (NaN when undefined).
        undefined: why the test is undefined, or ``""`` when it is defined: fewer than
            two runs of a method (so ``df`` may be 0 or negative), non-finite values,
            or no variation within either method (the pooled variance is zero).
    """

    a: str
    b: str
    mean_a: float
    mean_b: float
    t: float
    df: int
    p: float
    undefined: str = ""

    @property
    def defined(self) -> bool:
        """Whether the test has a t statistic and a p-value."""
        return not self.undefined

    def significant(self, level: float = 0.05) -> bool:
        """Whether ``p < level`` (False when the test is undefined)."""
        return bool(self.defined and np.isfinite(self.p) and self.p < level)


def ttest(a: str, values_a: npt.ArrayLike, b: str, values_b: npt.ArrayLike) -> TTest:
    """Student's t-test of two methods' per-run values (``scipy.stats.ttest_ind``).

    Undefined (t and p NaN, with the reason in :attr:`TTest.undefined`) with fewer than
    two values in either group, non-finite values, or zero variance in both groups,
    where the statistic is 0/0 or x/0: no evidence either way, not a result.
    """
    x = np.asarray(values_a, dtype=np.float64).ravel()
    y = np.asarray(values_b, dtype=np.float64).ravel()
    df = x.size + y.size - 2
    few = [f"{n} run{'' if n == 1 else 's'} of {name}" for name, n in ((a, x.size), (b, y.size))]
    few = [text for text, n in zip(few, (x.size, y.size), strict=True) if n < 2]
    if few:
        why = f"needs at least 2 runs of each method, has {' and '.join(few)}"
    elif not (np.isfinite(x).all() and np.isfinite(y).all()):
        why = "non-finite values"
    elif np.ptp(x) == 0.0 and np.ptp(y) == 0.0:
        why = "no variation: every run of each method has the same value"
    else:
        why = ""
    if why:
        t, p = math.nan, math.nan
    else:
        result = stats.ttest_ind(x, y, equal_var=True)
        t, p = float(result.statistic), float(result.pvalue)
    mean_a = float(x.mean()) if x.size else math.nan
    mean_b = float(y.mean()) if y.size else math.nan
    return TTest(a, b, mean_a, mean_b, float(t), df, float(p), why)


def pairwise_ttests(groups: Mapping[str, npt.ArrayLike]) -> list[TTest]:
    """:func:`ttest` for every pair of methods, in the mapping's order.

    Args:
        groups: method name -> per-run values (e.g. on-line mean return per run).

    Returns:
        One test per unordered pair ``(a, b)`` with ``a`` before ``b``.
    """
    return [ttest(a, groups[a], b, groups[b]) for a, b in itertools.combinations(groups, 2)]


def downsample(n: int, points: int = 1000) -> np.ndarray:
    """At most ``points`` evenly spaced indices into ``range(n)``, first and last included."""
    if points <= 0:
        return np.zeros(0, dtype=np.int64)
    if n <= points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, points).round().astype(np.int64))
