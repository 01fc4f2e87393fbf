"""Uniform allocation: the off-line baseline of Whiteson and Stone (GECCO 2006).

Off-line NEAT "iterates through the population repeatedly until e episodes are
complete" (Section 3.1), giving every candidate ``e / |P|`` episodes. The allocation
ignores every return, so it is purely exploratory within a generation.
"""

from __future__ import annotations

import numpy as np

from evalloc.allocators.base import EvaluationAllocator, Prior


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

    def _on_start(self, prior: Prior | None) -> None:
        self._cursor = 0
        self._n = self._stats.n_candidates

    def _choose(self, rng: np.random.Generator) -> int:
        c = self._cursor
        self._cursor = c + 1
        return c % self._n
