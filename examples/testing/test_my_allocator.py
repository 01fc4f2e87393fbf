"""A test file to copy: your own allocator checked by evalloc's testing kit.

Run it with ``python -m pytest examples/testing/test_my_allocator.py``. The pytest
plugin that comes with evalloc gives the fixtures (``bandit_population``,
``evalloc_rng``) and the marker (``evalloc_seeds``); nothing needs configuring.

``OptimisticGreedy`` stands for your rule: every candidate once, then the highest
``mean + bonus * sigma / sqrt(n)`` (sigma the generation's pooled deviation, n the
candidate's episodes, pending ones included). Replace it with yours and keep the tests.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from evalloc.allocators import Uniform, WarmUpAllocator
from evalloc.bandits import simulate
from evalloc.core import checks
from evalloc.testing import assert_allocator_beats, check_allocator, run_table
from evalloc.testing.strategies import tables_with_budgets


class OptimisticGreedy(WarmUpAllocator):
    """Every candidate once, then the highest mean plus ``bonus`` standard errors."""

    name = "optimistic-greedy"

    def __init__(self, bonus: float = 1.0) -> None:
        super().__init__()
        self.bonus = checks.real(bonus, "bonus", low=0.0)

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        s = self._stats
        n = np.maximum(s.count + s.pending, 1)
        with np.errstate(over="ignore"):  # returns near 1e300: the index may be inf
            index = s.mean + self.bonus * s.shared_std() / np.sqrt(n)
        return int(np.argmax(index))


def test_it_honours_the_allocator_contract():
    check_allocator(OptimisticGreedy)


def test_it_beats_uniform_allocation_on_regret():
    # Paired over 10 fixed seeds; a failure prints the effect size and the p-value.
    assert_allocator_beats(
        OptimisticGreedy, Uniform, family="gaussian", seeds=range(10), metric="regret"
    )


@pytest.mark.evalloc_seeds(0, 1, 2)
def test_it_spends_little_on_the_worst_half(bandit_population, evalloc_rng):
    population = bandit_population("gaussian", n_arms=10, budget=1000)
    result = simulate(OptimisticGreedy(bonus=0.5), population, evalloc_rng)
    worst_half = np.argsort(population.means)[:5]
    assert result.pulls[worst_half].sum() < 0.05 * 1000  # uniform allocation: 500


@settings(max_examples=50, deadline=None)
@given(tables_with_budgets())
def test_every_pick_is_a_candidate_for_any_table(table_and_budget):
    table, budget = table_and_budget
    picks = run_table(OptimisticGreedy(), table, budget, np.random.default_rng(0))
    assert picks.min() >= 0 and picks.max() < table.shape[0]
