"""Epsilon-greedy allocation (Whiteson and Stone, GECCO 2006, Section 3.1, Algorithm 1).

Before each episode: with probability epsilon a candidate drawn uniformly at random
from the population; otherwise the candidate with the best mean return so far in this
generation. The paper uses epsilon = 0.25 in both of its domains.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import N_OBSERVED, EvaluationAllocator, Prior, StatsRecord
from evalloc.core import checks


class EpsilonGreedyState(NamedTuple):
    """The per-generation record of :class:`EpsilonGreedy`."""

    stats: StatsRecord  # the generation's statistics
    score: np.ndarray  # (K,) float64: the mean where a return is known, -inf elsewhere
    epsilon: float  # the chance of a random pick


class EpsilonGreedy(EvaluationAllocator):
    """Algorithm 1: explore with probability ``epsilon``, else exploit the best mean.

    Exploitation takes the argmax of the mean over candidates with at least one
    episode; ties go to the lowest index. While no candidate has a return yet, every
    pick is random.

    Pending picks: none of this enters the rule; a batch is ``k`` independent draws
    (so greedy picks in one batch all go to the current best).

    Args:
        epsilon: probability of a random pick, in [0, 1]. 0 is greedy, 1 uniformly
            random. Default 0.25 (the paper's setting).
    """

    name = "egreedy"
    state_type = EpsilonGreedyState

    def __init__(self, epsilon: float = 0.25) -> None:
        super().__init__()
        self.epsilon = checks.probability(
            epsilon, "epsilon", why="the chance of a uniformly random pick"
        )

    def _on_start(self, prior: Prior | None) -> None:
        self._n = self._stats.n_candidates
        # The mean where a return is known, -inf elsewhere: argmax over it is the
        # exploitation step, with unevaluated candidates never chosen.
        self._score = np.full(self._n, -np.inf)
        self._state = EpsilonGreedyState(self._stats.record, self._score, self.epsilon)

    def _record(self) -> EpsilonGreedyState:
        return self._state

    def _on_observe(self, i: int, x: float) -> None:
        self._score[i] = self._stats.mean[i]

    def _choose(self, rng: np.random.Generator) -> int:
        if rng.random() < self.epsilon or self._stats.n_observed == 0:  # Algorithm 1, line 3
            # floor(u K) rather than rng.integers(K): the same uniform pick at a third
            # of the cost; min() guards against u K rounding up to K.
            return min(int(rng.random() * self._n), self._n - 1)
        return int(self._score.argmax())  # Algorithm 1, line 4: argmax_p f(p)

    def __repr__(self) -> str:
        return f"EpsilonGreedy(epsilon={self.epsilon})"


@numba.njit(cache=True)
def _choose_compiled(state: EpsilonGreedyState, rng: np.random.Generator) -> int:
    """:meth:`EpsilonGreedy._choose`: the same draws from the same generator, in order."""
    n = state.score.shape[0]
    if rng.random() < state.epsilon or state.stats.counters[N_OBSERVED] == 0:
        return min(int(rng.random() * n), n - 1)
    return int(np.argmax(state.score))


@numba.njit(cache=True)
def _observe_compiled(state: EpsilonGreedyState, i: int, x: float) -> None:
    state.score[i] = state.stats.mean[i]


compiled_rule.register(EpsilonGreedyState, _choose_compiled, _observe_compiled)
