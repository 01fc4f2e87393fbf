"""assert_allocator_beats: paired, fixed seeds, the effect and the p-value when it fails."""

from __future__ import annotations

import numpy as np
import pytest

from evalloc.allocators import IntervalEstimation, Uniform
from evalloc.bandits import FAMILIES, simulate
from evalloc.testing import assert_allocator_beats, compare_allocators


def test_interval_estimation_beats_uniform_on_every_family_and_metric():
    for family in FAMILIES:
        for metric in ("regret", "reward"):
            result = assert_allocator_beats(
                IntervalEstimation, Uniform, family=family, seeds=range(8), metric=metric
            )
            assert result.wins == 8 and result.p_value < 1e-3


def test_a_failure_gives_the_effect_size_and_the_p_value():
    with pytest.raises(AssertionError) as failure:
        assert_allocator_beats(Uniform, IntervalEstimation(), seeds=range(6))
    text = str(failure.value)
    assert text.startswith("Uniform did not beat IntervalEstimation(alpha=20.0")
    for part in ("advantage -", "95% CI", "effect size d = -", "paired t-test p = ", "0 wins"):
        assert part in text


def test_the_comparison_is_paired_on_common_populations():
    result = compare_allocators(IntervalEstimation, Uniform, seeds=[3, 4], n_arms=10, budget=300)
    for k, seed in enumerate([3, 4]):
        population = FAMILIES["gaussian"](np.random.default_rng([seed, 0]), 10, 300)
        own = simulate(IntervalEstimation(), population, np.random.default_rng([seed, 1]))
        assert result.mine[k] == own.regret
    assert result.advantage.tolist() == (result.baseline - result.mine).tolist()


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="family must be one of gaussian, bimodal"):
        compare_allocators(Uniform, Uniform, family="nope")
    with pytest.raises(ValueError, match="metric must be one of regret, reward, kendall_tau"):
        compare_allocators(Uniform, Uniform, metric="nope")
    with pytest.raises(ValueError, match="at least 2 seeds"):
        compare_allocators(Uniform, Uniform, seeds=[1])
