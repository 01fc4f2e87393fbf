"""``run_table``: one generation of an allocator on a fixed table of returns."""

from __future__ import annotations

from typing import Any

import numpy as np


def run_table(
    allocator: Any, rewards: np.ndarray, budget: int, rng: np.random.Generator
) -> np.ndarray:
    """Run ``allocator`` for ``budget`` episodes on ``rewards``.

    The j-th pull of arm i returns ``rewards[i, j % e]`` (an arm pulled more often than
    the table has columns starts its row again), so any budget works.

    Args:
        allocator: any allocator; ``start(K, budget)`` is called here.
        rewards: (K, e) float64, the table.
        budget: episodes of the generation.
        rng: the allocator's generator.

    Returns:
        (budget,) int64, the arm of each episode.
    """
    table = np.asarray(rewards, dtype=np.float64)
    k, e = table.shape
    allocator.start(k, budget)
    pulls = np.zeros(k, dtype=np.int64)
    picks = np.empty(budget, dtype=np.int64)
    for t in range(budget):
        i = int(allocator.select(rng))
        allocator.observe(i, table.item(i, pulls[i] % e))
        pulls[i] += 1
        picks[t] = i
    return picks
