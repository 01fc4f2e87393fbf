"""Bandit simulations: exact known means, common random numbers, metrics by hand."""

import numpy as np
import pytest

from evalloc.allocators import (
    ALLOCATORS,
    EvaluationAllocator,
    IntervalEstimation,
    Softmax,
    Uniform,
    make_allocator,
)
from evalloc.bandits import (
    FAMILIES,
    Population,
    bimodal,
    heavy_tailed,
    heteroscedastic_gaussian,
    rank_agreement,
    simulate,
    top_k_shortfall,
)


class AlwaysArm(EvaluationAllocator):
    """Pulls one fixed arm: the oracle when that arm is the best."""

    name = "always"

    def __init__(self, arm: int) -> None:
        super().__init__()
        self.arm = arm

    def _choose(self, rng):
        return self.arm


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_family_shapes_and_seed(family):
    a = FAMILIES[family](np.random.default_rng(1), n_arms=20, budget=500)
    b = FAMILIES[family](np.random.default_rng(1), n_arms=20, budget=500)
    assert a.rewards.shape == (20, 500) and a.means.shape == (20,) and a.stds.shape == (20,)
    assert a.n_arms == 20 and a.max_pulls == 500 and a.family == family
    np.testing.assert_array_equal(a.rewards, b.rewards)
    assert np.all(np.isfinite(a.rewards)) and np.all(a.stds > 0)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_known_means_and_stds_are_what_the_table_shows(family):
    pop = FAMILIES[family](np.random.default_rng(2), n_arms=10, budget=100_000)
    sem = pop.stds / np.sqrt(pop.max_pulls)
    z = (pop.rewards.mean(axis=1) - pop.means) / sem
    assert np.all(np.abs(z) < 4.5)
    # Student-t with 3 df has no fourth moment: the sample std converges slowly.
    tolerance = 0.25 if family == "heavy-tailed" else 0.02
    np.testing.assert_allclose(pop.rewards.std(axis=1), pop.stds, rtol=tolerance)


def test_gaussian_noise_spreads_at_least_tenfold():
    pop = heteroscedastic_gaussian(np.random.default_rng(0), n_arms=100, budget=10)
    assert pop.stds.max() / pop.stds.min() >= 10.0


def test_bimodal_has_two_modes_and_the_exact_mixture_mean():
    pop = bimodal(np.random.default_rng(0), n_arms=5, budget=20_000)
    failed = pop.rewards == -2500.0
    assert 0 < failed.mean() < 0.5
    q = failed.mean(axis=1)
    level = np.array([r[~f].mean() for r, f in zip(pop.rewards, failed, strict=True)])
    np.testing.assert_allclose((1 - q) * level + q * -2500.0, pop.rewards.mean(axis=1))
    np.testing.assert_allclose(pop.rewards.mean(axis=1), pop.means, atol=25.0)


def test_heavy_tailed_has_heavier_tails_than_gaussian():
    pop = heavy_tailed(np.random.default_rng(0), n_arms=5, budget=50_000)
    standardized = (pop.rewards - pop.means[:, None]) / pop.stds[:, None]
    assert (np.abs(standardized) > 5).mean() > 1e-4  # a Gaussian: 6e-7


def test_common_random_numbers_the_jth_pull_is_fixed():
    pop = heteroscedastic_gaussian(np.random.default_rng(3), n_arms=10, budget=1000)
    for alloc in (Uniform(), IntervalEstimation(), Softmax(tau=20.0)):
        res = simulate(alloc, pop, np.random.default_rng(4))
        for i in range(pop.n_arms):
            got = res.rewards[res.choices == i]
            np.testing.assert_array_equal(got, pop.rewards[i, : got.size])


def test_oracle_has_zero_regret_and_earns_the_best_row():
    pop = heteroscedastic_gaussian(np.random.default_rng(5), n_arms=10, budget=500)
    res = simulate(AlwaysArm(pop.best_arm), pop, np.random.default_rng(0))
    assert res.regret == 0.0 and res.realized_regret == 0.0
    assert res.total_reward == pytest.approx(pop.rewards[pop.best_arm].sum())
    np.testing.assert_allclose(res.cumulative_reward, np.cumsum(pop.rewards[pop.best_arm]))


def test_uniform_regret_by_hand():
    pop = heteroscedastic_gaussian(np.random.default_rng(6), n_arms=10, budget=500)
    res = simulate(Uniform(), pop, np.random.default_rng(0))
    gaps = pop.means.max() - pop.means
    assert res.regret == pytest.approx(50 * gaps.sum())
    np.testing.assert_array_equal(res.pulls, np.full(10, 50))
    assert res.cumulative_regret.shape == (500,)
    assert np.all(np.diff(res.cumulative_regret) >= 0)


def test_top_k_shortfall_and_kendall_tau_by_hand():
    true = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    assert top_k_shortfall(true, true, 2) == 0.0
    assert top_k_shortfall(true, -true, 2) == pytest.approx(4.5 - 1.5)
    assert top_k_shortfall(true, true + 100.0, 5) == 0.0
    # Unevaluated arms (NaN) rank last: the top 2 estimated are arms 0 and 1.
    est = np.array([0.0, 1.0, np.nan, np.nan, np.nan])
    assert top_k_shortfall(true, est, 2) == pytest.approx(4.5 - 1.5)
    assert rank_agreement(true, true * 3.0) == pytest.approx(1.0)
    assert rank_agreement(true, -true) == pytest.approx(-1.0)
    assert rank_agreement(true, np.array([np.nan, 1.0, 2.0, 3.0, 4.0])) == pytest.approx(1.0)
    with pytest.raises(ValueError, match=r"k must be in 1 \.\. 5"):
        top_k_shortfall(true, true, 6)


def test_result_metrics_are_consistent():
    pop = heteroscedastic_gaussian(np.random.default_rng(7), n_arms=20, budget=2000)
    res = simulate(IntervalEstimation(), pop, np.random.default_rng(0))
    assert res.pulls.sum() == 2000
    np.testing.assert_array_equal(res.pulls, res.estimates.count)
    assert res.total_reward == pytest.approx(res.cumulative_reward[-1])
    assert res.top_k_shortfall(4) >= 0.0
    assert -1.0 <= res.kendall_tau <= 1.0
    # An allocator that ignores the returns ranks the arms better than one that
    # exploits; a sanity check that the metric measures estimates, not reward.
    uni = simulate(Uniform(), pop, np.random.default_rng(0))
    assert uni.kendall_tau > res.kendall_tau


@pytest.mark.parametrize("workers", [1, 7, 64])
def test_simulate_with_workers_spends_the_budget(workers):
    pop = heteroscedastic_gaussian(np.random.default_rng(8), n_arms=10, budget=300)
    res = simulate(IntervalEstimation(), pop, np.random.default_rng(0), workers=workers)
    assert res.choices.shape == (300,) and res.pulls.sum() == 300


def test_simulate_budget_below_the_table():
    pop = heteroscedastic_gaussian(np.random.default_rng(9), n_arms=10, budget=300)
    assert simulate(Uniform(), pop, np.random.default_rng(0), budget=100).pulls.sum() == 100
    with pytest.raises(ValueError, match=r"budget must be in 1 \.\. 300"):
        simulate(Uniform(), pop, np.random.default_rng(0), budget=301)


def test_bad_family_parameters():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="noise_min <= noise_max"):
        heteroscedastic_gaussian(rng, noise_min=10.0, noise_max=1.0)
    with pytest.raises(ValueError, match="df > 2"):
        heavy_tailed(rng, df=2.0)
    with pytest.raises(ValueError, match="max_failure_prob"):
        bimodal(rng, max_failure_prob=1.5)
    with pytest.raises(ValueError, match="n_arms >= 1"):
        bimodal(rng, n_arms=0)
    with pytest.raises(ValueError, match="rewards has 2 rows"):
        Population("x", np.zeros(3), np.ones(3), np.zeros((2, 5)))


def _make(name):
    return make_allocator(name, **({"tau": 1.0} if name == "softmax" else {}))


def _python_simulation(allocator, population, rng, e):
    """simulate's reference: select/observe in Python, the j-th pull of arm i fixed."""
    allocator.start(population.n_arms, e)
    pulls = np.zeros(population.n_arms, dtype=np.int64)
    choices, rewards = [], []
    for _ in range(e):
        i = allocator.select(rng)
        x = float(population.rewards[i, pulls[i]])
        pulls[i] += 1
        allocator.observe(i, x)
        choices.append(i)
        rewards.append(x)
    return np.array(choices), np.array(rewards), allocator.estimates()


@pytest.mark.parametrize("name", sorted(ALLOCATORS))
@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_simulate_runs_the_compiled_rule_with_the_python_loops_picks(name, family):
    """simulate takes an allocator's compiled rule when it has one: the same choices,
    returns, estimates and random stream as select/observe in Python."""
    population = FAMILIES[family](np.random.default_rng(7), n_arms=12, budget=300)
    fast_rng, slow_rng = np.random.default_rng(11), np.random.default_rng(11)
    result = simulate(_make(name), population, fast_rng, budget=250)
    choices, rewards, estimates = _python_simulation(_make(name), population, slow_rng, 250)
    np.testing.assert_array_equal(result.choices, choices)
    np.testing.assert_array_equal(result.rewards, rewards)
    np.testing.assert_array_equal(result.estimates.mean, estimates.mean)
    np.testing.assert_array_equal(result.estimates.count, estimates.count)
    assert fast_rng.bit_generator.state == slow_rng.bit_generator.state


def test_simulate_on_returns_beyond_the_compiled_range_and_on_a_nan_return():
    """Returns of 1e300 leave the compiled rule for Python mid-generation (same picks);
    a NaN in the table is refused as the Python loop refuses it."""
    population = FAMILIES["gaussian"](np.random.default_rng(3), n_arms=5, budget=60)
    huge = Population("huge", population.means * 1e298, population.stds * 1e298,
                      population.rewards * 1e298)  # fmt: skip
    result = simulate(make_allocator("kg"), huge, np.random.default_rng(1))
    choices, _, _ = _python_simulation(make_allocator("kg"), huge, np.random.default_rng(1), 60)
    np.testing.assert_array_equal(result.choices, choices)
    table = population.rewards.copy()
    table[2, 0] = np.nan
    broken = Population("broken", population.means, population.stds, table)
    with pytest.raises(ValueError, match=r"NaN|finite"):
        simulate(make_allocator("ie"), broken, np.random.default_rng(1))
