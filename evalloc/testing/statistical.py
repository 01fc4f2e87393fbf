"""``assert_allocator_beats``: a paired comparison of two allocators on bandits with known answers.

Each seed draws one population of a family of :mod:`evalloc.bandits` (known arm
means, a fixed table of returns) and runs both allocators on it with generators of
the same seed, so both meet the same return for the same (arm, pull): the paired
difference per seed is free of the noise they share. A one-sided paired t-test on the
differences decides; the failure message carries the effect size (mean difference with
its 95% confidence interval, Cohen's d of the differences), the p-value and the
wins and losses, so a failure says by how much, not only that.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from evalloc.bandits import FAMILIES, SimulationResult, simulate

#: What a comparison can measure, and whether larger is better.
METRICS: dict[str, tuple[Callable[[SimulationResult], float], bool]] = {
    "regret": (lambda r: r.regret, False),
    "reward": (lambda r: r.total_reward, True),
    "kendall_tau": (lambda r: r.kendall_tau, True),
}


@dataclass(frozen=True)
class Comparison:
    """The paired comparison of two allocators (``mine`` against ``baseline``).

    Attributes:
        metric: what was measured per seed ("regret", "reward", "kendall_tau").
        mine, baseline: (n_seeds,) float64, the metric per seed.
        advantage: (n_seeds,) float64, how much better ``mine`` did per seed (baseline
            minus mine for regret, mine minus baseline otherwise): positive is better.
        mean, ci_low, ci_high: the mean advantage and its 95% t confidence interval.
        effect_size: Cohen's d of the paired differences (mean / standard deviation).
        p_value: one-sided paired t-test of "mine is better".
        wins, losses: seeds on which ``mine`` did better, worse.
    """

    metric: str
    mine: np.ndarray
    baseline: np.ndarray
    advantage: np.ndarray
    mean: float
    ci_low: float
    ci_high: float
    effect_size: float
    p_value: float
    wins: int
    losses: int

    def __str__(self) -> str:
        return (
            f"{self.metric}: advantage {self.mean:.4g} (95% CI {self.ci_low:.4g} .. "
            f"{self.ci_high:.4g}), effect size d = {self.effect_size:.3g}, one-sided paired "
            f"t-test p = {self.p_value:.3g}, {self.wins} wins and {self.losses} losses over "
            f"{self.advantage.size} seeds"
        )


def compare_allocators(
    mine: Any,
    baseline: Any,
    *,
    family: str = "gaussian",
    seeds: Iterable[int] = range(20),
    metric: str = "regret",
    n_arms: int = 20,
    budget: int = 2000,
    workers: int = 1,
) -> Comparison:
    """Run two allocators paired on the same populations and compare them.

    Args:
        mine, baseline: allocators (each copied for every seed) or functions of no
            arguments that build one.
        family: a key of :data:`evalloc.bandits.FAMILIES` ("gaussian", "bimodal",
            "heavy-tailed").
        seeds: one population and one allocator generator per seed (at least 2).
        metric: a key of :data:`METRICS`.
        n_arms, budget: K and e of every population.
        workers: picks in flight (1: sequential; see :func:`evalloc.bandits.simulate`).

    Returns:
        The :class:`Comparison`.

    Raises:
        ValueError: for an unknown family or metric, or fewer than two seeds.
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}; got {family!r}")
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}; got {metric!r}")
    seeds = [int(s) for s in seeds]
    if len(seeds) < 2:
        raise ValueError(f"a paired test needs at least 2 seeds; got {len(seeds)}")
    measure, larger_is_better = METRICS[metric]
    make_mine, make_baseline = _factory(mine), _factory(baseline)
    a: list[float] = []
    b: list[float] = []
    for seed in seeds:
        population = FAMILIES[family](np.random.default_rng([seed, 0]), n_arms, budget)
        for make, out in ((make_mine, a), (make_baseline, b)):
            result = simulate(make(), population, np.random.default_rng([seed, 1]), workers=workers)
            out.append(measure(result))
    x, y = np.array(a), np.array(b)
    advantage = x - y if larger_is_better else y - x
    return _paired(metric, x, y, advantage)


def assert_allocator_beats(
    mine: Any,
    baseline: Any,
    *,
    family: str = "gaussian",
    seeds: Iterable[int] = range(20),
    metric: str = "regret",
    alpha: float = 0.01,
    n_arms: int = 20,
    budget: int = 2000,
    workers: int = 1,
) -> Comparison:
    """Assert that ``mine`` does better than ``baseline``, paired, at level ``alpha``.

    Arguments as :func:`compare_allocators`; ``alpha`` is the level of the one-sided
    paired t-test. Fixed seeds make the test itself deterministic: it passes or fails
    the same way on every run.

    Returns:
        The :class:`Comparison`, for further assertions.

    Raises:
        AssertionError: when the p-value is not below ``alpha``; the message gives the
            effect size, its confidence interval, the p-value and the wins and losses.

    Example::

        assert_allocator_beats(lambda: MyRule(), Uniform, family="gaussian",
                               seeds=range(20), metric="regret")
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1); got {alpha!r}")
    result = compare_allocators(
        mine,
        baseline,
        family=family,
        seeds=seeds,
        metric=metric,
        n_arms=n_arms,
        budget=budget,
        workers=workers,
    )
    if not result.p_value < alpha:
        raise AssertionError(
            f"{_label(mine)} did not beat {_label(baseline)} on {family} bandits "
            f"(K = {n_arms}, e = {budget}) at level {alpha}: {result}"
        )
    return result


def _paired(metric: str, x: np.ndarray, y: np.ndarray, advantage: np.ndarray) -> Comparison:
    from scipy import stats  # here: scipy.stats takes about 0.6 s to import

    n = advantage.size
    mean = float(advantage.mean())
    sd = float(advantage.std(ddof=1))
    if sd == 0.0:  # identical advantage on every seed: the t statistic is not defined
        p = 0.0 if mean > 0 else 1.0
        low = high = mean
        d = math.inf if mean > 0 else (-math.inf if mean < 0 else 0.0)
    else:
        p = float(stats.ttest_1samp(advantage, 0.0, alternative="greater").pvalue)
        half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
        low, high = mean - half, mean + half
        d = mean / sd
    return Comparison(
        metric=metric,
        mine=x,
        baseline=y,
        advantage=advantage,
        mean=mean,
        ci_low=low,
        ci_high=high,
        effect_size=d,
        p_value=p,
        wins=int(np.sum(advantage > 0)),
        losses=int(np.sum(advantage < 0)),
    )


def _factory(allocator_or_factory: Any) -> Callable[[], Any]:
    if not isinstance(allocator_or_factory, type) and hasattr(allocator_or_factory, "select"):
        template = allocator_or_factory
        return lambda: copy.deepcopy(template)
    if callable(allocator_or_factory):
        return allocator_or_factory
    raise ValueError(
        f"expected an allocator or a function that builds one; got {allocator_or_factory!r}"
    )


def _label(allocator_or_factory: Any) -> str:
    if isinstance(allocator_or_factory, type):
        return allocator_or_factory.__name__
    if hasattr(allocator_or_factory, "select"):
        return repr(allocator_or_factory)
    return repr(allocator_or_factory())
