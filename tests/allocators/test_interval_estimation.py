"""IntervalEstimation (Algorithm 3): the index by hand, z from scipy, warm-up, sigma."""

import math

import numpy as np
import pytest
from scipy.stats import norm

from evalloc.allocators import IntervalEstimation


def _hand_bounds(returns, z, std_estimate, pending=None):
    """mean + z * std / sqrt(n) from the raw returns, computed independently."""
    n_cand = len(returns)
    pending = np.zeros(n_cand, dtype=int) if pending is None else pending
    multi = [np.array(r) for r in returns if len(r) >= 2]
    if multi:
        ss = sum(((r - r.mean()) ** 2).sum() for r in multi)
        pooled = math.sqrt(ss / sum(len(r) - 1 for r in multi))
    else:
        pooled = float(np.std([r[0] for r in returns if r], ddof=1))
    bounds = np.full(n_cand, -np.inf)
    for i, r in enumerate(returns):
        if not r:
            continue
        own = std_estimate == "own" and len(r) >= 2
        std = float(np.std(r, ddof=1)) if own else pooled
        bounds[i] = np.mean(r) + z * std / math.sqrt(len(r) + pending[i])
    return bounds


def test_alpha_20_gives_the_papers_z():
    assert IntervalEstimation().z == pytest.approx(1.2816, abs=1e-4)


@pytest.mark.parametrize("alpha", [1.0, 5.0, 20.0, 50.0, 90.0])
@pytest.mark.parametrize("std_estimate", ["pooled", "own"])
def test_index_equals_hand_computed_bound(alpha, std_estimate, rng):
    z = norm.ppf(0.5 + (100 - alpha) / 200)
    n = 6
    true = np.linspace(-100.0, -50.0, n)
    noise = np.geomspace(5.0, 50.0, n)
    alloc = IntervalEstimation(alpha=alpha, std_estimate=std_estimate)
    assert alloc.z == pytest.approx(z, rel=1e-12)
    alloc.start(n, 300)
    returns = [[] for _ in range(n)]
    hand = np.zeros(n)
    for t in range(300):
        i = alloc.select(rng)
        if t >= n:  # after the warm-up, every pick is the argmax of the hand bound
            assert i == int(np.argmax(hand))
        x = float(true[i] + noise[i] * rng.normal())
        alloc.observe(i, x)
        returns[i].append(x)
        if t >= n - 1 and t < 299:
            hand = _hand_bounds(returns, z, std_estimate)
            np.testing.assert_allclose(alloc.upper_bounds(), hand, rtol=1e-9)


def test_bound_right_after_warm_up_uses_the_spread_of_first_returns(rng):
    firsts = [-120.0, -80.0, -100.0, -95.0]
    alloc = IntervalEstimation()
    alloc.start(4, 10)
    for _ in range(4):
        i = alloc.select(rng)
        alloc.observe(i, firsts[i])
    spread = float(np.std(firsts, ddof=1))
    np.testing.assert_allclose(alloc.upper_bounds(), np.array(firsts) + alloc.z * spread)
    assert alloc.select(rng) == 1


def test_pending_picks_count_as_episodes_in_the_bound(rng):
    n = 10
    alloc = IntervalEstimation()
    alloc.start(n, 100)
    for _ in range(2 * n):  # returns +1 then -1 for everyone: equal bounds
        i = alloc.select(rng)
        alloc.observe(i, 1.0 if alloc.stats.count[i] == 0 else -1.0)
    np.testing.assert_array_equal(alloc.stats.count, np.full(n, 2))
    returns = [[1.0, -1.0] for _ in range(n)]
    batch = alloc.select_batch(n, rng)
    # Each pick narrows its own bound, so a batch spreads over the candidates.
    assert sorted(batch.tolist()) == list(range(n))
    pending = np.ones(n, dtype=int)
    hand = _hand_bounds(returns, alloc.z, "pooled", pending=pending)
    np.testing.assert_allclose(alloc.upper_bounds(), hand)


def test_warm_up_evaluates_each_candidate_once_in_index_order(rng):
    alloc = IntervalEstimation()
    alloc.start(8, 100)
    picks = []
    for _ in range(8):
        i = alloc.select(rng)
        alloc.observe(i, 1000.0 if i == 0 else 0.0)
        picks.append(i)
    assert picks == list(range(8))


def test_concentrates_once_the_best_is_clear(rng):
    alloc = IntervalEstimation()
    alloc.start(5, 1000)
    for _ in range(1000):
        i = alloc.select(rng)
        alloc.observe(i, (100.0 if i == 2 else 0.0) + rng.normal())
    assert alloc.stats.count[2] > 950


@pytest.mark.parametrize("alpha", [0.0, 100.0, -5.0, 150.0])
def test_alpha_outside_open_interval_is_rejected(alpha):
    with pytest.raises(ValueError, match=r"alpha .* \(0, 100\)"):
        IntervalEstimation(alpha=alpha)


def test_unknown_std_estimate_is_rejected():
    with pytest.raises(ValueError, match="std_estimate must be one of"):
        IntervalEstimation(std_estimate="posterior")


def test_the_default_is_algorithm_3s_own_deviation():
    assert IntervalEstimation().std_estimate == "own"
    assert "std_estimate='own'" in repr(IntervalEstimation())


def _past_warm_up(std_estimate, returns):
    """An allocator whose statistics hold ``returns`` per candidate, warm-up over."""
    alloc = IntervalEstimation(std_estimate=std_estimate)
    alloc.start(len(returns), 10)
    for i, values in enumerate(returns):
        for x in values:
            alloc.record(i, x)  # the warm-up passes over recorded candidates
    return alloc


def test_own_and_pooled_indices_by_hand(rng):
    """Equal means 12; spreads sqrt(8) and sqrt(0.5); a candidate with one episode."""
    returns = [[10.0, 14.0], [11.5, 12.5], [12.0]]
    pooled = math.sqrt((8.0 + 0.5) / (1 + 1 + 0))  # sum of m2 / sum of (e(p) - 1)
    for std_estimate, sigma in (
        ("own", [math.sqrt(8.0), math.sqrt(0.5), pooled]),  # one episode: the pooled value
        ("pooled", [pooled, pooled, pooled]),
    ):
        alloc = _past_warm_up(std_estimate, returns)
        z = alloc.z
        hand = [12.0 + z * sigma[0] / math.sqrt(2), 12.0 + z * sigma[1] / math.sqrt(2)]
        hand.append(12.0 + z * sigma[2] / math.sqrt(1))
        np.testing.assert_allclose(alloc.upper_bounds(), hand, rtol=1e-15)
        assert alloc.select(rng) == int(np.argmax(hand))
        if std_estimate == "own":
            assert hand[0] > hand[1]  # the noisier candidate's interval is wider
        else:
            assert hand[0] == hand[1]
