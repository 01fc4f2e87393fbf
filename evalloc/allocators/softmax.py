"""Softmax (Boltzmann) allocation (Whiteson and Stone, GECCO 2006, Section 3.2,
Algorithm 2, Eq. 3).

Every candidate is evaluated once first, to initialize its fitness; then each episode
goes to candidate p with probability ``exp(f(p) / tau) / sum_p' exp(f(p') / tau)``
(Eq. 3), where f(p) is p's mean return so far. The paper sets tau = 50 in mountain car
and 500 in server job scheduling: tau is on the scale of the returns, so there is no
universal default and it must be given.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import AFTER_WARM_UP, Prior, StatsRecord, WarmUpAllocator
from evalloc.core import checks

# SoftmaxState.stale: the weight to recompute at the next draw, a candidate or one of these.
ALL_STALE, NONE_STALE = -1, -2


class SoftmaxState(NamedTuple):
    """The per-generation record of :class:`Softmax`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (K,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    weights: np.ndarray  # (K,) float64: exp((f(p) - top) / tau) as of the last draw
    top: np.ndarray  # (1,) float64: the largest mean at the last draw
    stale: np.ndarray  # (1,) int64: weight to recompute: a candidate, ALL_ or NONE_STALE
    tau: float  # the temperature


class Softmax(WarmUpAllocator):
    """Algorithm 2: one episode each in index order, then Boltzmann selection (Eq. 3).

    The probabilities are computed with the largest mean subtracted first, which
    leaves Eq. 3 unchanged and keeps ``exp`` finite for returns in the thousands.
    A draw uses one uniform number and the inverse of the cumulative distribution;
    Algorithm 2's loop of sequential coin flips (lines 7-9) picks from the same
    distribution with up to K numbers.

    Pending picks: the rule just draws from Eq. 3 over the candidates with a return;
    picks in flight do not change the probabilities.

    The weights are kept between draws: ``exp((f(p) - max f) / tau)`` is recomputed only
    for the candidate observed since the last draw, unless the largest mean moved (then
    for all); the same values, summed and searched in the same order as
    :func:`_boltzmann_draw` does, with one ``exp`` per draw instead of K.

    Args:
        tau: temperature, > 0, in units of the returns. Larger is closer to uniform.
            The paper: 50 for mountain car, 500 for job scheduling.
    """

    name = "softmax"
    state_type = SoftmaxState

    def __init__(self, tau: float) -> None:
        super().__init__()
        self.tau = checks.real(
            tau,
            "tau",
            low=0.0,
            low_open=True,
            why="a temperature on the scale of the returns; the paper used 50 and 500",
        )

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        self._state = SoftmaxState(
            self._stats.record,
            self._warm,
            self._cursor,
            np.zeros(self._stats.n_candidates),
            np.full(1, -np.inf),
            np.full(1, ALL_STALE, dtype=np.int64),
            self.tau,
        )

    def _record(self) -> SoftmaxState:
        return self._state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        return int(_kept_draw(self._state, rng.random()))

    def _on_observe(self, i: int, x: float) -> None:
        stale = self._state.stale
        stale[0] = i if stale[0] == NONE_STALE or stale[0] == i else ALL_STALE

    def selection_probabilities(self) -> np.ndarray:
        """Eq. 3 over the candidates with a return (0 for the others), in plain numpy.

        The readable reference for what :meth:`select` draws from after the warm-up.

        Returns:
            (K,) float64 probabilities summing to 1; all NaN while no return is known.
        """
        s = self.stats
        seen = s.count > 0
        if not seen.any():
            return np.full(s.n_candidates, np.nan)
        z = np.where(seen, s.mean / self.tau, -np.inf)
        w = np.exp(z - z.max())  # Eq. (3), shifted by the max for stability
        return w / w.sum()

    def __repr__(self) -> str:
        return f"Softmax(tau={self.tau})"


@numba.njit(cache=True)
def _boltzmann_draw(
    mean: np.ndarray, count: np.ndarray, tau: float, u: float, weights: np.ndarray
) -> int:
    """Index drawn with probability Eq. 3 among ``count > 0``, by inverse CDF at ``u``."""
    n = mean.shape[0]
    top = -np.inf
    for i in range(n):
        if count[i] > 0 and mean[i] > top:
            top = mean[i]
    total = 0.0
    for i in range(n):
        if count[i] > 0:
            w = math.exp((mean[i] - top) / tau)  # Eq. (3), numerator / exp(max / tau)
            weights[i] = w
            total += w
        else:
            weights[i] = 0.0
    return _inverse_cdf(weights, count, total, u)


@numba.njit(cache=True)
def _kept_draw(state: SoftmaxState, u: float) -> int:
    """:func:`_boltzmann_draw` at ``u`` with the weights kept in ``state`` between
    draws: the same weights, sum and pick (see :class:`Softmax`)."""
    mean, count, weights, tau = state.stats.mean, state.stats.counts, state.weights, state.tau
    n = mean.shape[0]
    top = -np.inf
    for i in range(n):
        if count[i] > 0 and mean[i] > top:
            top = mean[i]
    stale = state.stale[0]
    if stale == ALL_STALE or top != state.top[0]:
        for i in range(n):
            weights[i] = math.exp((mean[i] - top) / tau) if count[i] > 0 else 0.0  # Eq. (3)
        state.top[0] = top
    elif stale >= 0:
        weights[stale] = math.exp((mean[stale] - top) / tau)
    state.stale[0] = NONE_STALE
    total = 0.0
    for i in range(n):
        if count[i] > 0:
            total += weights[i]
    return _inverse_cdf(weights, count, total, u)


@numba.njit(cache=True)
def _choose_compiled(state: SoftmaxState, rng: np.random.Generator) -> int:
    i = compiled_rule.warm_up_pick(state.stats, state.warm, state.cursor)
    if i != AFTER_WARM_UP:
        return i
    return _kept_draw(state, rng.random())


@numba.njit(cache=True)
def _observe_compiled(state: SoftmaxState, i: int, x: float) -> None:
    stale = state.stale[0]
    state.stale[0] = i if stale == NONE_STALE or stale == i else ALL_STALE


compiled_rule.register(SoftmaxState, _choose_compiled, _observe_compiled)


@numba.njit(cache=True, inline="always")
def _inverse_cdf(weights: np.ndarray, count: np.ndarray, total: float, u: float) -> int:
    """The candidate where the weights of ``count > 0``, summed in index order, first
    pass ``u * total``: the one walk of both draws."""
    target = u * total
    last = -1
    for i in range(weights.shape[0]):
        if count[i] > 0:
            target -= weights[i]
            last = i
            if target < 0.0:
                return i
    return last  # only when rounding leaves target >= 0 after the last weight
