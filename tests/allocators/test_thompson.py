"""Thompson sampling: Normal-Gamma updates, the t sampler, scale-freeness, batches."""

from __future__ import annotations

import math

import numpy as np
import pytest
from alloc_helpers import feed, first_picks, scripted_run, small_population
from scipy import stats

from evalloc.allocators.base import Prior
from evalloc.allocators.interval_estimation import IntervalEstimation
from evalloc.allocators.thompson import (
    ThompsonSampling,
    _polar_t,
    normal_gamma_posterior,
    normal_gamma_update,
)
from evalloc.bandits import FAMILIES, simulate


def test_normal_gamma_sequential_updates_equal_the_batch_posterior():
    rng = np.random.default_rng(0)
    xs = rng.normal(3.0, 2.0, 25)
    prior = (1.5, 0.7, 2.0, 3.0)  # mu0, kappa0, alpha0, beta0
    belief = prior
    for x in xs:
        belief = normal_gamma_update(*belief, float(x))
    batch = normal_gamma_posterior(
        np.array([xs.size]),
        np.array([xs.mean()]),
        np.array([np.sum((xs - xs.mean()) ** 2)]),
        *(np.array([p]) for p in prior),
    )
    np.testing.assert_allclose(belief, [b[0] for b in batch], rtol=1e-12)


def test_normal_gamma_posterior_by_hand():
    # two observations 1 and 3, prior mu0 = 0, kappa0 = 1, alpha0 = 1, beta0 = 1
    mu, kappa, alpha, beta = normal_gamma_posterior(
        np.array([2]), np.array([2.0]), np.array([2.0]), *(np.array([v]) for v in (0, 1, 1, 1))
    )
    assert (mu[0], kappa[0], alpha[0]) == pytest.approx((4.0 / 3.0, 3.0, 2.0))
    assert beta[0] == pytest.approx(1.0 + 1.0 + 1.0 * 2.0 * 4.0 / (2.0 * 3.0))


def test_posterior_uses_the_pooled_variance_as_empirical_bayes_prior():
    alloc = ThompsonSampling(prior_dof=4.0)
    feed(alloc, [[1.0, 3.0], [4.0], [0.0, 1.0, 2.0]], budget=60)
    var = 4.0 / 3.0
    mu, kappa, alpha, beta = alloc.posterior()
    np.testing.assert_allclose(mu, [2.0, 4.0, 1.0])
    np.testing.assert_allclose(kappa, [2.0, 1.0, 3.0])
    np.testing.assert_allclose(alpha, [2.0 + 1.0, 2.0 + 0.5, 2.0 + 1.5])
    np.testing.assert_allclose(beta, 2.0 * var + np.array([2.0, 0.0, 2.0]) / 2.0)


def test_the_ada_clip_bounds_every_draw():
    returns = [[-10.0, 10.0], [1.0] * 200]  # pooled sd 1; arm 0's own spread is huge
    # Ada-UCB bound of arm 0: H = 2 + min(2, sqrt(400)) = 4, 0 + sqrt(0.25 log(300/4) / 2)
    assert np.sqrt(0.25 * np.log(300 / 4) / 2) < 0.75  # < arm 1's mean, 1.0
    picks_clipped = first_picks(lambda: ThompsonSampling(clip="ada"), returns, 300, range(300))
    picks_plain = first_picks(lambda: ThompsonSampling(clip=None), returns, 300, range(300))
    assert picks_clipped.count(0) == 0  # arm 1's draws stay within 1 +- 0.05
    assert picks_plain.count(0) > 30  # unclipped, arm 0's heavy-tailed draws often win


@pytest.mark.parametrize("dof", [1.0, 3.0, 12.0, 500.0])
def test_polar_sampler_draws_student_t(dof):
    u = np.random.default_rng(int(dof)).random(60_000)
    draws, pos = [], 0
    while True:
        t, pos = _polar_t(u, pos, dof)
        if math.isnan(t):
            break
        draws.append(t)
    assert len(draws) > 20_000
    assert stats.kstest(draws, stats.t(dof).cdf).pvalue > 1e-3


@pytest.mark.parametrize("a, b", [(3.0, -1000.0), (0.01, 7.0)])
def test_affine_change_of_rewards_leaves_the_choices_unchanged(a, b):
    pop = small_population(8)
    plain = scripted_run(ThompsonSampling(), pop.rewards, 600, seed=4)
    moved = scripted_run(ThompsonSampling(), a * pop.rewards + b, 600, seed=4)
    np.testing.assert_array_equal(plain, moved)


def test_same_generator_same_choices_and_different_seeds_differ():
    pop = small_population(9)
    a = scripted_run(ThompsonSampling(), pop.rewards, 600, seed=1)
    b = scripted_run(ThompsonSampling(), pop.rewards, 600, seed=1)
    c = scripted_run(ThompsonSampling(), pop.rewards, 600, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_draws_are_never_above_the_moss_clip():
    # arm 0: huge own spread. Pooled sd 5; MOSS bound of arm 0 = 5 + 5 sqrt(log(8 / 4) / 2)
    # ~ 7.9 < 8, arm 1 the same bound: draws of arm 0 above it would otherwise win far
    # more often.
    picks = first_picks(
        lambda: ThompsonSampling(prior_dof=1.0, clip="moss", clip_c=1.0),
        [[0.0, 10.0], [4.0, 6.0]],
        8,
        range(400),
    )
    assert 0.3 < np.mean(np.array(picks) == 0) < 0.7


def test_batch_draws_are_independent_and_ignore_pending():
    pop = small_population(10)
    alloc = ThompsonSampling()
    scripted = scripted_run(alloc, pop.rewards, 300, seed=0)  # budget left: 0
    assert scripted.shape == (300,)
    alloc.start(pop.n_arms, 600)
    rng = np.random.default_rng(1)
    for i in range(pop.n_arms):
        alloc.select(rng)
        alloc.observe(i, float(pop.rewards[i, 0]))
    batch = alloc.select_batch(64, rng)
    # independent draws: the batch spreads over several plausible arms, with repeats
    assert 1 < len(set(batch.tolist())) < 64


def test_a_prior_sets_the_mean_prior():
    alloc = ThompsonSampling(skip_z=None)
    prior = Prior(mean=np.array([10.0, 0.0]), std=np.array([1.0, 1.0]))
    feed(alloc, [[0.0, 2.0], [1.0, 1.0]], budget=20, prior=prior)
    mu, kappa, _, _ = alloc.posterior()
    # pooled variance 1: the prior is worth one episode
    np.testing.assert_allclose(kappa, [3.0, 3.0])
    np.testing.assert_allclose(mu, [(10.0 + 2.0) / 3.0, (0.0 + 2.0) / 3.0])


@pytest.mark.parametrize(
    "kwargs",
    [{"prior_dof": 0.0}, {"prior_dof": -1}, {"clip_c": 0.0}, {"clip_c": "x"}, {"clip": "ucb"}],
)
def test_invalid_hyperparameters_are_rejected(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        ThompsonSampling(**kwargs)


def _family_rewards(family: str, seeds: range, make_alloc, prior_error: float | None = None):
    out = []
    for s in seeds:
        pop = FAMILIES[family](np.random.default_rng(s))
        rng = np.random.default_rng(4000 + s)  # the benchmark's allocator seeds
        if prior_error is None:
            out.append(simulate(make_alloc(), pop, rng).total_reward)
            continue
        err = prior_error * float(np.std(pop.means))
        noise = np.random.default_rng(20_000 + s).standard_normal(pop.n_arms)
        prior = Prior(mean=pop.means + err * noise, std=np.full(pop.n_arms, err))
        alloc = make_alloc()
        alloc.start(pop.n_arms, pop.max_pulls, prior=prior)
        pulls = np.zeros(pop.n_arms, dtype=np.int64)
        total = 0.0
        for _ in range(pop.max_pulls):
            i = alloc.select(rng)
            total += pop.rewards[i, pulls[i]]
            alloc.observe(i, float(pop.rewards[i, pulls[i]]))
            pulls[i] += 1
        out.append(total)
    return np.array(out)


def _pooled_ie():
    return IntervalEstimation(std_estimate="pooled")


@pytest.mark.slow
def test_beats_interval_estimation_on_at_least_two_families():
    """The acceptance claim, paired on common random numbers, one setting throughout
    (K = 100, e = 10,000; seeds 1000-1299, apart from the seeds 0-59 the defaults were
    chosen on). TS's advantage is in the mean: it avoids the rare generations in which
    interval estimation settles on a near-best candidate, so it takes a few hundred
    generations to show (benchmarks/allocator_comparison.py measures 500). The claim was
    measured against interval estimation with the pooled deviation, its default until
    the paper's own-deviation index became the default (issue 14 re-measures it)."""
    seeds = range(1000, 1300)
    significant = []
    for family in FAMILIES:
        ts, ie = [], []
        for s in seeds:  # each population drawn once, for both (drawing is a third of the cost)
            pop = FAMILIES[family](np.random.default_rng(s))
            for out, make in ((ts, ThompsonSampling), (ie, _pooled_ie)):
                rng = np.random.default_rng(4000 + s)  # the benchmark's allocator seeds
                out.append(simulate(make(), pop, rng).total_reward)
        ts, ie = np.array(ts), np.array(ie)
        p = stats.ttest_rel(ts, ie).pvalue
        significant.append(bool((ts - ie).mean() > 0 and p < 0.05))
    assert sum(significant) >= 2, significant


@pytest.mark.slow
def test_an_inherited_prior_pays():
    """A calibrated prior (error half the spread of the means) lets the allocator skip
    the first episode of weak candidates and shrink toward the prior: more reward."""
    seeds = range(3000, 3030)
    plain = _family_rewards("gaussian", seeds, ThompsonSampling)
    informed = _family_rewards("gaussian", seeds, ThompsonSampling, prior_error=0.5)
    assert (informed - plain).mean() > 0 and stats.ttest_rel(informed, plain).pvalue < 0.01
