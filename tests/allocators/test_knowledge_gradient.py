"""Online knowledge gradient: f(z) and the index by hand, scale-freeness, relabelling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from alloc_helpers import feed, scripted_run, small_population
from scipy.stats import norm

from evalloc.allocators.base import Prior
from evalloc.allocators.knowledge_gradient import KnowledgeGradient, kg_f, kg_value


@pytest.mark.parametrize("z", [0.0, -0.3, -1.0, -2.5, -7.9, -8.1, -12.0, -14.9, -15.1, -25.0])
def test_f_matches_scipy_including_the_tail(z):
    # z Phi(z) + phi(z), with the tail through the log-survival function for accuracy
    x = -z
    exact = norm.pdf(x) - x * norm.sf(x)
    assert kg_f(z) == pytest.approx(exact, rel=1e-6, abs=1e-300)


def test_f_by_hand():
    assert kg_f(0.0) == pytest.approx(1.0 / math.sqrt(2.0 * math.pi))
    assert kg_f(-1.0) == pytest.approx(-0.15865525393145707 + 0.24197072451914337)


def test_index_matches_a_hand_computation():
    alloc = KnowledgeGradient()
    feed(alloc, [[1.0, 3.0], [4.0], [0.0, 1.0, 2.0]], budget=60)
    sigma = math.sqrt(4.0 / 3.0)  # pooled: m2 = 2 + 0 + 2, dof = 3
    horizon = 60 - 6 - 1
    means, counts = [2.0, 4.0, 1.0], [2, 1, 3]
    best_other = [4.0, 2.0, 4.0]
    want = []
    for m, n, o in zip(means, counts, best_other, strict=True):
        st = sigma / math.sqrt(n * (n + 1))
        z = -abs(m - o) / st
        want.append(m + horizon * st * (z * norm.cdf(z) + norm.pdf(z)))
    np.testing.assert_allclose(alloc.indices(), want, rtol=1e-12)
    assert alloc.select(np.random.default_rng(0)) == int(np.argmax(want))


def test_kg_value_is_zero_without_uncertainty_and_largest_at_a_tie():
    assert kg_value(1.0, 2.0, 0.0) == 0.0
    assert kg_value(1.0, 1.0, 2.0) > kg_value(1.0, 1.5, 2.0) > kg_value(1.0, 3.0, 2.0) > 0


def test_exploration_stops_at_the_end_of_the_budget():
    alloc = KnowledgeGradient()
    feed(alloc, [[0.0, 2.0], [1.5]], budget=6)  # 3 spent: 2 decisions after this one
    assert alloc.select(np.random.default_rng(0)) == 1  # KG value still pays
    feed(alloc, [[0.0, 2.0], [0.9]], budget=4)  # last episode: H = 0, pure exploitation
    assert alloc.select(np.random.default_rng(0)) == 0


@pytest.mark.parametrize("a, b", [(3.0, -1000.0), (0.01, 7.0)])
def test_affine_change_of_rewards_leaves_the_choices_unchanged(a, b):
    pop = small_population(5)
    plain = scripted_run(KnowledgeGradient(), pop.rewards, 600)
    moved = scripted_run(KnowledgeGradient(), a * pop.rewards + b, 600)
    np.testing.assert_array_equal(plain, moved)


def test_relabelling_the_arms_permutes_the_choices():
    pop = small_population(6)
    perm = np.random.default_rng(7).permutation(pop.n_arms)
    plain = scripted_run(KnowledgeGradient(), pop.rewards, 600)
    relabelled = scripted_run(KnowledgeGradient(), pop.rewards[perm], 600)
    k = pop.n_arms
    np.testing.assert_array_equal(plain[k:], perm[relabelled[k:]])


def test_pending_picks_lower_the_value_of_information():
    alloc = KnowledgeGradient()
    feed(alloc, [[0.0, 1.0], [0.2, 0.8], [0.1, 0.9]], budget=60)
    before = alloc.indices()
    i = alloc.select(np.random.default_rng(0))  # now pending
    after = alloc.indices()
    assert after[i] < before[i]


def test_prior_pseudo_episodes_enter_the_posterior_mean():
    alloc = KnowledgeGradient(skip_z=None)
    prior = Prior(mean=np.array([10.0, 0.0]), std=np.array([1.0, 1e6]))
    feed(alloc, [[0.0, 2.0], [1.0, 1.0]], budget=20, prior=prior)
    sigma2 = 2.0 / 2.0  # pooled: m2 = 2 + 0 over dof 2
    n0 = sigma2 / 1.0
    want_mu0 = (n0 * 10.0 + 2 * 1.0) / (n0 + 2)
    idx = alloc.indices()
    # The prior pulls arm 0 from 1.0 up to 4.0; three pooled std above arm 1, its KG
    # value is negligible, so the index is the posterior mean.
    assert idx[0] == pytest.approx(want_mu0)
    assert idx[1] == pytest.approx(1.0)  # a vague prior leaves the sample mean


def test_an_unevaluated_candidate_with_a_prior_is_eligible():
    alloc = KnowledgeGradient(skip_z=1.0)
    alloc.start(3, 30, prior=Prior(mean=np.array([0.0, -100.0, 0.0]), std=np.ones(3)))
    rng = np.random.default_rng(0)
    first = [alloc.select(rng) for _ in range(2)]
    for i in first:
        alloc.observe(i, 0.0 if i == 0 else 1.0)
    assert first == [0, 2]
    assert np.isfinite(alloc.indices()[1])


def test_invalid_skip_z_is_rejected():
    with pytest.raises(ValueError, match="skip_z"):
        KnowledgeGradient(skip_z=-0.5)


def test_the_bounded_scan_picks_what_the_plain_scan_picks():
    """_kg_argmax skips candidates whose bound on the index cannot beat the best so far;
    the pick is the plain scan's (kg_argmax_gaussian over the same posterior), ties and
    zero noise included."""
    from evalloc.allocators.knowledge_gradient import _kg_argmax, kg_argmax_gaussian

    rng = np.random.default_rng(0)
    for _ in range(4000):
        k = int(rng.integers(1, 40))
        count = rng.integers(0, 6, k)
        scale = rng.choice([1e-3, 1.0, 50.0])
        mean = np.where(count > 0, rng.integers(-3, 4, k) * scale, 0.0)  # ties in the index
        if rng.random() < 0.5:
            mean = mean + rng.normal(0.0, scale, k) * (count > 0)
        pending = rng.integers(0, 2, k)
        prior_mean = rng.normal(0.0, scale, k)
        prior_precision = np.where(rng.random(k) < 0.5, 0.0, rng.uniform(0.1, 2.0, k))
        prior_precision /= scale**2
        sigma = float(rng.choice([0.0, 0.1, 1.0, 3.0])) * scale
        horizon = float(rng.choice([0.0, 1.0, 30.0, 1e4]))
        mu, n = np.empty(k), np.empty(k)
        pick = _kg_argmax(
            mean, count, pending, 0.0, 1.0, prior_mean, prior_precision, sigma, horizon, mu, n
        )
        eligible = n >= 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            st = sigma / np.sqrt(n * (n + 1.0))
        assert pick == kg_argmax_gaussian(mu, st, eligible, horizon)
