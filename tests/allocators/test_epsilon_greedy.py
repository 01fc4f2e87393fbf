"""EpsilonGreedy (Algorithm 1): greedy at epsilon 0, uniform at 1, epsilon in between."""

import numpy as np
import pytest
from scipy.stats import binomtest, chisquare

from evalloc.allocators import EpsilonGreedy


def _greedy_choice(alloc):
    s = alloc.stats
    return int(np.argmax(np.where(s.count > 0, s.mean, -np.inf)))


def test_epsilon_zero_is_greedy_over_evaluated_candidates(rng):
    alloc = EpsilonGreedy(epsilon=0.0)
    n = 10
    alloc.start(n, 2000)
    true = rng.normal(0.0, 0.2, n)  # close means, noisy returns: the lead changes hands
    # None evaluated yet: the first picks are random; take a batch so several
    # candidates get a return before the rule turns greedy.
    first = alloc.select_batch(n, rng)
    assert len(set(first.tolist())) > 1
    for i in first:
        alloc.observe(int(i), true[i] + 2.0 * rng.normal())
    switches = 0
    previous = -1
    while alloc.remaining:
        expected = _greedy_choice(alloc)
        i = alloc.select(rng)
        assert i == expected
        switches += i != previous
        previous = i
        alloc.observe(i, true[i] + 2.0 * rng.normal())
    assert switches > 1  # the greedy choice did move between candidates


def test_greedy_ties_go_to_the_lowest_index(rng):
    alloc = EpsilonGreedy(epsilon=0.0)
    alloc.start(6, 100)
    picks = alloc.select_batch(30, rng)
    for i in picks:
        alloc.observe(int(i), 5.0)
    evaluated = np.flatnonzero(alloc.stats.count > 0)
    assert alloc.select(rng) == evaluated.min()


def test_epsilon_one_is_uniformly_random(rng):
    n, draws = 10, 20_000
    alloc = EpsilonGreedy(epsilon=1.0)
    alloc.start(n, draws)
    for _ in range(draws):
        i = alloc.select(rng)
        alloc.observe(i, float(i) * 100.0)  # a clear best, which must not attract picks
    counts = alloc.stats.count
    assert chisquare(counts).pvalue > 0.001


def test_epsilon_sets_the_fraction_of_random_picks(rng):
    # Once one candidate is clearly best, a non-best pick can only come from the
    # random branch, which lands off the best with probability eps (K - 1) / K.
    n, draws, eps = 10, 20_000, 0.25
    alloc = EpsilonGreedy(epsilon=eps)
    alloc.start(n, draws + n)
    for i in alloc.select_batch(n, rng):
        alloc.observe(int(i), 0.0)
    off_best = 0
    for _ in range(draws):
        i = alloc.select(rng)
        alloc.observe(i, 1000.0 if i == 3 else 0.0)
        off_best += i != 3
    # The first draws may precede candidate 3's first return; those are few.
    p = binomtest(off_best, draws, eps * (n - 1) / n).pvalue
    assert p > 0.001


def test_random_while_nothing_is_evaluated(rng):
    alloc = EpsilonGreedy(epsilon=0.0)
    alloc.start(50, 500)
    picks = alloc.select_batch(200, rng)
    assert chisquare(np.bincount(picks, minlength=50)).pvalue > 0.001


@pytest.mark.parametrize("eps", [-0.1, 1.5, float("nan")])
def test_epsilon_outside_unit_interval_is_rejected(eps):
    with pytest.raises(ValueError, match=r"epsilon"):
        EpsilonGreedy(epsilon=eps)
