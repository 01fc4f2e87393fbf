"""Uniform: the off-line baseline's round robin, exactly."""

import numpy as np
import pytest

from evalloc.allocators import Uniform


def _run(alloc, n, budget, rng):
    alloc.start(n, budget)
    choices = []
    for _ in range(budget):
        i = alloc.select(rng)
        alloc.observe(i, -float(i))
        choices.append(i)
    return np.array(choices)


def test_every_candidate_gets_e_over_k_in_round_robin_order(rng):
    choices = _run(Uniform(), 7, 7 * 5, rng)
    np.testing.assert_array_equal(choices, np.arange(35) % 7)
    np.testing.assert_array_equal(np.bincount(choices), np.full(7, 5))


def test_remainder_goes_to_the_first_candidates(rng):
    choices = _run(Uniform(), 7, 7 * 5 + 3, rng)
    np.testing.assert_array_equal(np.bincount(choices), [6, 6, 6, 5, 5, 5, 5])


@pytest.mark.parametrize("k", [1, 3, 7, 10])
def test_batches_continue_the_cycle(rng, k):
    alloc = Uniform()
    alloc.start(7, 40)
    picks = []
    while alloc.remaining:
        batch = alloc.select_batch(min(k, alloc.remaining), rng)
        picks.extend(batch.tolist())
        for i in batch[::-1]:  # any order of arrival
            alloc.observe(int(i), 0.0)
    np.testing.assert_array_equal(picks, np.arange(40) % 7)
