"""Interval-estimation allocation (Whiteson and Stone, GECCO 2006, Section 3.3,
Algorithm 3; Kaelbling 1993).

Every candidate is evaluated once first; then each episode goes to the candidate with
the highest upper bound of a (100 - alpha)% confidence interval on its mean,
``f(p) + z * sigma(p) / sqrt(e(p))`` with ``z = Phi^-1(0.5 + (100 - alpha) / 200)``
(Phi the standard normal CDF; the paper's z((100 - alpha) / 200) bounds an area of
(100 - alpha) / 200 on [0, z]). alpha = 20, the paper's setting, gives z = 1.2816.

sigma(p) is the standard deviation of p's own returns, as Algorithm 3 writes it
(``std_estimate="own"``, the default). The paper does not say what it is before p has
two episodes; there it is the generation's pooled within-candidate standard deviation
(:meth:`~evalloc.allocators.base.RunningStats.shared_std`), so that every candidate
starts with an interval as wide as the generation's noise. ``std_estimate="pooled"``
uses that pooled value for every candidate at every count (this project's default
before; a variant).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import (
    AFTER_WARM_UP,
    N_PENDING,
    SPENT,
    Prior,
    StatsRecord,
    WarmUpAllocator,
)
from evalloc.core import checks

STD_ESTIMATES = ("own", "pooled")


class IntervalEstimationState(NamedTuple):
    """The per-generation record of :class:`IntervalEstimation`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (K,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    z: float  # the bound's width in standard errors
    own: bool  # sigma(p) from p's own returns (else the pooled value)
    # The compiled pick's memo for the own deviation (see _choose_compiled): only the
    # observed candidate's bound changes, except the ones that read the pooled value.
    memo_bound: np.ndarray  # (K,) float64: the bound with the own deviation; the mean where
    # count == 1; -inf where count == 0
    memo_pooled: np.ndarray  # (K,) float64: 1.0 where count == 1 (z times the pooled value
    # is added), else 0.0
    memo_spent: np.ndarray  # (1,) int64: the episodes spent when the memo was last right


def confidence_z(alpha: float) -> tuple[float, float]:
    """``(alpha, z)``: ``alpha`` checked (0 < alpha < 100) and Algorithm 3's
    ``z = Phi^-1(0.5 + (100 - alpha) / 200)``, the one z of every interval-estimation rule.

    Raises:
        ValueError: for an alpha outside (0, 100).
    """
    a = checks.real(
        alpha,
        "alpha",
        low=0.0,
        high=100.0,
        low_open=True,
        high_open=True,
        why="it sets a (100 - alpha)% confidence interval",
    )
    # scipy.special's ndtri is what scipy.stats.norm.ppf calls, so z is the same to
    # the last bit; importing it here, not scipy.stats at module level, keeps
    # `import evalloc.allocators` cheap (scipy.stats takes about 0.6 s to import).
    from scipy.special import ndtri

    return a, float(ndtri(0.5 + (100.0 - a) / 200.0))  # z((100 - alpha) / 200)


class IntervalEstimation(WarmUpAllocator):
    """Algorithm 3: one episode each in index order, then the highest upper bound.

    The standard deviation sigma in the bound, by ``std_estimate``:

    - ``"own"`` (default; Algorithm 3's sigma(p)): each candidate's own sample standard
      deviation (ddof=1) once it has two episodes; while it has fewer, the pooled value
      below.
    - ``"pooled"``: for every candidate, the pooled value
      (:meth:`~evalloc.allocators.base.RunningStats.shared_std`): the pooled
      within-candidate sample standard deviation of the generation,
      ``sqrt(sum_p m2(p) / sum_p (e(p) - 1))`` over candidates with ``e(p) >= 1``
      (those with one episode add nothing); before any candidate has two episodes,
      the sample standard deviation (ddof=1) of the first-episode returns across
      candidates, the spread the generation has shown so far.

    With fewer than two returns in the whole generation there is no spread to go on
    and the pooled value is 0. Ties in the bound go to the lowest index.

    Pending picks: counted as episodes in ``e(p)`` (the bound narrows as if they had
    been observed, with the mean unchanged), so a batch spreads over the candidates
    with the highest bounds instead of repeating one.

    Args:
        alpha: the interval is a (100 - alpha)% confidence interval; in (0, 100).
            Smaller is more exploratory. Default 20 (the paper's), z = 1.2816.
        std_estimate: ``"own"`` (default, the paper's) or ``"pooled"``, as above.
    """

    name = "ie"
    state_type = IntervalEstimationState

    def __init__(self, alpha: float = 20.0, std_estimate: str = "own") -> None:
        super().__init__()
        self.alpha, self.z = confidence_z(alpha)
        checks.one_of(std_estimate, "std_estimate", STD_ESTIMATES)
        self.std_estimate = std_estimate

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        self._own = self.std_estimate == "own"
        k = self._stats.n_candidates
        self._state = IntervalEstimationState(
            self._stats.record,
            self._warm,
            self._cursor,
            self.z,
            self._own,
            np.full(k, -np.inf),  # no candidate has an episode yet
            np.zeros(k),
            np.zeros(1, dtype=np.int64),
        )

    def _record(self) -> IntervalEstimationState:
        return self._state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        s = self._stats
        sigma = s.shared_std()
        return int(
            _highest_bound(s.mean, s.count, s.pending, s.m2, s.m2_scale, self.z, sigma, self._own)
        )

    def upper_bounds(self) -> np.ndarray:
        """The index of Algorithm 3, line 6, in plain numpy: the readable reference.

        Returns:
            (K,) float64 ``mean + z * sigma / sqrt(count + pending)`` for candidates
            with a return, -inf for the others.
        """
        s = self.stats
        seen = s.count > 0
        sigma = np.full(s.n_candidates, s.shared_std())
        if self._own:
            two = s.count > 1
            sigma[two] = np.sqrt(s.m2[two] / (s.count[two] - 1)) / s.m2_scale
        n = np.maximum(s.count + s.pending, 1)
        bound = s.mean + self.z * sigma / np.sqrt(n)  # Algorithm 3, line 6
        return np.where(seen, bound, -np.inf)

    def __repr__(self) -> str:
        return f"IntervalEstimation(alpha={self.alpha}, std_estimate={self.std_estimate!r})"


@numba.njit(cache=True)
def _highest_bound(
    mean: np.ndarray,
    count: np.ndarray,
    pending: np.ndarray,
    m2: np.ndarray,
    m2_scale: float,
    z: float,
    shared_std: float,
    own: bool,
) -> int:
    """argmax over ``count > 0`` of ``mean + z sigma / sqrt(count + pending)``; ``m2``
    holds squared deviations times ``m2_scale ** 2`` (:class:`RunningStats`)."""
    best = -1
    best_bound = -np.inf
    for i in range(mean.shape[0]):
        c = count[i]
        if c == 0:
            continue
        sigma = math.sqrt(m2[i] / (c - 1)) / m2_scale if own and c > 1 else shared_std
        bound = _bound(mean[i], z, sigma, c + pending[i])
        if bound > best_bound:
            best = i
            best_bound = bound
    return best


@numba.njit(cache=True, inline="always")
def _bound(mean: float, z: float, sigma: float, n: int) -> float:
    """Algorithm 3, line 6: ``mean + z sigma / sqrt(n)``, the one expression both paths
    evaluate (so that the memo of the compiled pick holds the same bits)."""
    return mean + z * sigma / math.sqrt(n)


@numba.njit(cache=True, inline="always")
def _remember(state: IntervalEstimationState, i: int) -> None:
    """Candidate i's entry of the memo, from its statistics."""
    stats = state.stats
    c = stats.counts[i]
    if c == 0:
        state.memo_bound[i] = -np.inf
        state.memo_pooled[i] = 0.0
    elif c == 1:
        state.memo_bound[i] = stats.mean[i]
        state.memo_pooled[i] = 1.0
    else:
        sigma = math.sqrt(stats.m2[i] / (c - 1)) / stats.totals[1]
        state.memo_bound[i] = _bound(stats.mean[i], state.z, sigma, c + stats.pending[i])
        state.memo_pooled[i] = 0.0


@numba.njit(cache=True)
def _choose_compiled(state: IntervalEstimationState, rng: np.random.Generator) -> int:
    stats = state.stats
    i = compiled_rule.warm_up_pick(stats, state.warm, state.cursor)
    if i != AFTER_WARM_UP:
        return i
    sigma = compiled_rule.shared_std(stats)
    if sigma < 0.0:
        return compiled_rule.ASK_SHARED_STD
    counters = stats.counters
    shift = state.z * sigma  # z sigma / sqrt(1): the bound of a candidate with one episode
    if state.own and counters[N_PENDING] == 0 and stats.totals[1] == 1.0 and abs(shift) < np.inf:
        # With the own deviation, a candidate's bound changes only when it is observed,
        # unless it has one episode (then it reads the pooled value, the same shift for
        # all): the memo keeps the rest, and the pick is one pass without a square root
        # or a division, bit for bit _highest_bound's (mean + 1.0 * shift is
        # mean + z sigma / sqrt(1); a bound + 0.0 * shift is the bound). The memo is
        # right while every episode since it was built went through _observe_compiled.
        if state.memo_spent[0] != counters[SPENT]:
            for i in range(stats.counts.shape[0]):
                _remember(state, i)
            state.memo_spent[0] = counters[SPENT]
        bound, pooled = state.memo_bound, state.memo_pooled
        best = -1
        best_bound = -np.inf
        for i in range(bound.shape[0]):
            b = bound[i] + pooled[i] * shift
            if b > best_bound:
                best = i
                best_bound = b
        return best
    return _highest_bound(
        stats.mean,
        stats.counts,
        stats.pending,
        stats.m2,
        stats.totals[1],
        state.z,
        sigma,
        state.own,
    )


@numba.njit(cache=True)
def _observe_compiled(state: IntervalEstimationState, i: int, x: float) -> None:
    # The statistics are all the rule reads; the memo follows them when it was right
    # before this episode (else the next pick rebuilds it).
    spent = state.stats.counters[SPENT]
    if state.own and state.memo_spent[0] == spent - 1:
        _remember(state, i)
        state.memo_spent[0] = spent


compiled_rule.register(IntervalEstimationState, _choose_compiled, _observe_compiled)
