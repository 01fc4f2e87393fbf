"""Uniform allocation: the off-line baseline of Whiteson and Stone (GECCO 2006).

Off-line NEAT "iterates through the population repeatedly until e episodes are
complete" (Section 3.1), giving every candidate ``e / |P|`` episodes. The allocation
ignores every return, so it is purely exploratory within a generation.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import EvaluationAllocator, Prior, StatsRecord


class UniformState(NamedTuple):
    """The per-generation record of :class:`Uniform`."""

    stats: StatsRecord  # the generation's statistics
    cursor: np.ndarray  # (1,) int64: picks made so far (the round-robin position)


class Uniform(EvaluationAllocator):
    """Round robin: candidates 0, 1, ..., K-1, 0, 1, ... until the budget is spent.

    With a budget that is not a multiple of K, the first ``budget % K`` candidates get
    one episode more than the others.

    Pending picks: the round-robin position counts picks, not returns, so a batch of
    k picks continues the cycle and the allocation stays balanced however the budget
    is split into batches.

    Example::

        alloc = Uniform()
        alloc.start(4, budget=6)
        [alloc.select(rng) for _ in range(6)]   # 0, 1, 2, 3, 0, 1 (no observe needed
                                                # before the next select)
    """

    name = "uniform"
    state_type = UniformState

    def _on_start(self, prior: Prior | None) -> None:
        self._state = UniformState(self._stats.record, np.zeros(1, dtype=np.int64))
        self._n = self._stats.n_candidates

    def _record(self) -> UniformState:
        return self._state

    def _choose(self, rng: np.random.Generator) -> int:
        cursor = self._state.cursor
        c = int(cursor[0])
        cursor[0] = c + 1
        return c % self._n


@numba.njit(cache=True)
def _choose_compiled(state: UniformState, rng: np.random.Generator) -> int:
    c = state.cursor[0]
    state.cursor[0] = c + 1
    return c % state.stats.counts.shape[0]


@numba.njit(cache=True)
def _observe_compiled(state: UniformState, i: int, x: float) -> None:
    pass  # round robin reads no return


compiled_rule.register(UniformState, _choose_compiled, _observe_compiled, ignores_returns=True)
