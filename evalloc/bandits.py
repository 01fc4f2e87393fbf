"""Bandit simulations with known answers, for testing and comparing allocators.

Within one generation, evaluation allocation is a K-armed bandit problem (Whiteson and
Stone, GECCO 2006, Section 3): each candidate is an arm whose episode returns are
noisy draws around its true fitness, and the budget is e pulls. A :class:`Population`
is one such generation with *known* arm means, so regret and ranking quality can be
measured exactly.

Common random numbers: a population holds a table ``rewards[i, j]``, the return of
the j-th pull of arm i, drawn once from its seed. Every allocator run on the same
population sees the same return for the same (arm, pull) pair, so two allocators are
compared pairwise, their difference free of the noise they share.

Families (scales chosen to resemble the paper's domains, whose returns are negative,
from tens to thousands):

- :func:`heteroscedastic_gaussian`: Gaussian noise whose standard deviation spreads
  30x across arms.
- :func:`bimodal`: episodes that sometimes fail badly (a fixed failure return, as a
  car that never reaches the goal or a robot that falls), else Gaussian.
- :func:`heavy_tailed`: Student-t noise with 3 degrees of freedom, large returns as in
  job scheduling.

Example::

    rng = np.random.default_rng(0)
    population = heteroscedastic_gaussian(rng)            # K = 100, e = 10,000
    result = simulate(IntervalEstimation(), population, rng)
    result.regret, result.kendall_tau, result.top_k_shortfall(20)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from evalloc.allocators.base import EvaluationAllocator
from evalloc.core import checks
from evalloc.core.records import Estimates
from evalloc.runtime.episodes import InlineEpisodes, run_episodes


@dataclass(frozen=True, eq=False)
class Population:
    """One generation: K arms with known means and a pre-drawn table of returns.

    Attributes:
        family: name of the family that drew it.
        means: (K,) float64, the exact expected return of each arm.
        stds: (K,) float64, the exact standard deviation of each arm's return.
        rewards: (K, e) float64, ``rewards[i, j]`` is the return of the j-th pull of
            arm i (common random numbers).
    """

    family: str
    means: np.ndarray  # (K,), float64
    stds: np.ndarray  # (K,), float64
    rewards: np.ndarray  # (K, e), float64

    def __post_init__(self) -> None:
        k = self.means.shape[0]
        if self.means.shape != (k,) or self.stds.shape != (k,) or self.rewards.ndim != 2:
            raise ValueError("a Population needs means (K,), stds (K,) and rewards (K, e)")
        if self.rewards.shape[0] != k:
            raise ValueError(
                f"rewards has {self.rewards.shape[0]} rows but there are {k} arm means"
            )

    @property
    def n_arms(self) -> int:
        """K, the number of arms (candidates)."""
        return int(self.means.shape[0])

    @property
    def max_pulls(self) -> int:
        """e, the columns of the table: the largest budget this population supports."""
        return int(self.rewards.shape[1])

    @property
    def best_arm(self) -> int:
        """Index of the arm with the highest true mean (the lowest such index)."""
        return int(np.argmax(self.means))


def heteroscedastic_gaussian(
    rng: np.random.Generator,
    n_arms: int = 100,
    budget: int = 10_000,
    mean_loc: float = -500.0,
    mean_scale: float = 100.0,
    noise_min: float = 10.0,
    noise_max: float = 300.0,
) -> Population:
    """Gaussian returns whose noise differs by ``noise_max / noise_min`` across arms.

    Arm means are ``Normal(mean_loc, mean_scale)``; the noise standard deviations are
    ``noise_min .. noise_max`` evenly spaced on a log scale, in random order across
    arms, so the spread is exactly the ratio (30x by default).

    Args:
        rng: the source of all randomness.
        n_arms: K. budget: e, pulls the table holds per arm.
        mean_loc, mean_scale: distribution of the true means.
        noise_min, noise_max: smallest and largest noise standard deviation (> 0).

    Returns:
        The population.
    """
    _check_sizes(n_arms, budget)
    if not 0.0 < noise_min <= noise_max:
        raise ValueError(
            f"need 0 < noise_min <= noise_max; got noise_min={noise_min}, noise_max={noise_max}"
        )
    means = rng.normal(mean_loc, mean_scale, n_arms)
    stds = rng.permutation(np.geomspace(noise_min, noise_max, n_arms))
    rewards = means[:, None] + stds[:, None] * rng.standard_normal((n_arms, budget))
    return Population("gaussian", means, stds, rewards)


def bimodal(
    rng: np.random.Generator,
    n_arms: int = 100,
    budget: int = 10_000,
    success_low: float = -300.0,
    success_high: float = -50.0,
    success_noise: float = 20.0,
    failure_return: float = -2500.0,
    max_failure_prob: float = 0.5,
) -> Population:
    """Episodes that succeed around a per-arm level or fail with a fixed bad return.

    Arm i fails with probability ``q_i ~ Uniform(0, max_failure_prob)`` and then
    returns ``failure_return`` (like mountain car's 2,500-step timeout); otherwise it
    returns ``Normal(m_i, success_noise)`` with ``m_i ~ Uniform(success_low,
    success_high)``. The mean is exactly ``(1 - q_i) m_i + q_i F`` and the variance
    ``(1 - q_i) s^2 + q_i (1 - q_i) (m_i - F)^2``.

    Args:
        rng: the source of all randomness.
        n_arms: K. budget: e, pulls the table holds per arm.
        success_low, success_high: range of the per-arm success levels m_i.
        success_noise: standard deviation s of a successful episode (>= 0).
        failure_return: F, the return of a failed episode.
        max_failure_prob: largest failure probability, in [0, 1].

    Returns:
        The population.
    """
    _check_sizes(n_arms, budget)
    if not (success_low <= success_high and success_noise >= 0 and 0 <= max_failure_prob <= 1):
        raise ValueError(
            "need success_low <= success_high, success_noise >= 0 and "
            f"0 <= max_failure_prob <= 1; got {success_low}, {success_high}, "
            f"{success_noise}, {max_failure_prob}"
        )
    level = rng.uniform(success_low, success_high, n_arms)
    q = rng.uniform(0.0, max_failure_prob, n_arms)
    means = (1.0 - q) * level + q * failure_return
    stds = np.sqrt((1.0 - q) * success_noise**2 + q * (1.0 - q) * (level - failure_return) ** 2)
    fails = rng.random((n_arms, budget)) < q[:, None]
    success = level[:, None] + success_noise * rng.standard_normal((n_arms, budget))
    rewards = np.where(fails, failure_return, success)
    return Population("bimodal", means, stds, rewards)


def heavy_tailed(
    rng: np.random.Generator,
    n_arms: int = 100,
    budget: int = 10_000,
    mean_loc: float = -10_500.0,
    mean_scale: float = 150.0,
    scale_min: float = 20.0,
    scale_max: float = 400.0,
    df: float = 3.0,
) -> Population:
    """Returns ``m_i + s_i * T`` with T Student-t with ``df`` degrees of freedom.

    Means ``m_i ~ Normal(mean_loc, mean_scale)`` (job-scheduling-sized returns); scales
    ``s_i`` evenly spaced on a log scale from ``scale_min`` to ``scale_max`` in random
    order. The mean is exactly ``m_i`` and the standard deviation
    ``s_i sqrt(df / (df - 2))``; with df = 3 the variance is finite but the fourth
    moment is not, so sample standard deviations are themselves very noisy.

    Args:
        rng: the source of all randomness.
        n_arms: K. budget: e, pulls the table holds per arm.
        mean_loc, mean_scale: distribution of the true means.
        scale_min, scale_max: range of the noise scales (> 0).
        df: degrees of freedom, > 2 so that the standard deviation exists.

    Returns:
        The population.
    """
    _check_sizes(n_arms, budget)
    if not (0.0 < scale_min <= scale_max and df > 2.0):
        raise ValueError(
            f"need 0 < scale_min <= scale_max and df > 2; got scale_min={scale_min}, "
            f"scale_max={scale_max}, df={df}"
        )
    means = rng.normal(mean_loc, mean_scale, n_arms)
    scales = rng.permutation(np.geomspace(scale_min, scale_max, n_arms))
    stds = scales * np.sqrt(df / (df - 2.0))
    rewards = means[:, None] + scales[:, None] * rng.standard_t(df, (n_arms, budget))
    return Population("heavy-tailed", means, stds, rewards)


BanditFamily = Callable[..., Population]

FAMILIES: dict[str, BanditFamily] = {
    "gaussian": heteroscedastic_gaussian,
    "bimodal": bimodal,
    "heavy-tailed": heavy_tailed,
}


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """What one allocator did with one population.

    Attributes:
        true_means: (K,) the population's arm means.
        choices: (budget,) int64, the arm of each episode, in the order observed.
        rewards: (budget,) float64, the return of each episode.
        estimates: the allocator's estimates at the end of the generation.
        best_reward: the total return of always pulling the best arm, on the same
            table (the first ``budget`` pulls of the best arm).
    """

    true_means: np.ndarray  # (K,), float64
    choices: np.ndarray  # (budget,), int64
    rewards: np.ndarray  # (budget,), float64
    estimates: Estimates
    best_reward: float

    @property
    def cumulative_reward(self) -> np.ndarray:
        """(budget,) running total of the returns."""
        return np.cumsum(self.rewards)

    @property
    def total_reward(self) -> float:
        """Sum of all returns of the generation."""
        return float(self.rewards.sum())

    @property
    def cumulative_regret(self) -> np.ndarray:
        """(budget,) running total of ``max_i mu_i - mu_chosen``: the expected regret
        against always pulling the best arm (free of the returns' noise)."""
        gaps = self.true_means.max() - self.true_means[self.choices]
        return np.cumsum(gaps)

    @property
    def regret(self) -> float:
        """Total expected regret against always pulling the best arm."""
        return float(self.cumulative_regret[-1])

    @property
    def realized_regret(self) -> float:
        """``best_reward - total_reward``, on the same draws (can be negative)."""
        return self.best_reward - self.total_reward

    @property
    def pulls(self) -> np.ndarray:
        """(K,) int64 episodes given to each arm."""
        return np.bincount(self.choices, minlength=self.true_means.shape[0])

    def top_k_shortfall(self, k: int) -> float:
        """How much worse the estimated top k are than the true top k.

        The mean true value of the k best arms minus the mean true value of the k
        arms with the best estimated means (unevaluated arms ranked last, ties by
        index). 0 when the estimates pick a set as good as the true top k.
        """
        return top_k_shortfall(self.true_means, self.estimates.mean, k)

    @property
    def kendall_tau(self) -> float:
        """Kendall's tau-b between the true means and the estimated means
        (unevaluated arms ranked last)."""
        return rank_agreement(self.true_means, self.estimates.mean)


def simulate(
    allocator: EvaluationAllocator,
    population: Population,
    rng: np.random.Generator,
    budget: int | None = None,
    workers: int = 1,
) -> SimulationResult:
    """Run one generation of ``allocator`` on ``population``.

    Args:
        allocator: any allocator; ``start`` is called here.
        population: the arms; the j-th pull of arm i returns ``rewards[i, j]`` (common
            random numbers: whichever allocator pulls it).
        rng: the allocator's randomness (the returns are fixed by the population).
        budget: episodes; default the population's ``max_pulls``.
        workers: picks in flight, k >= 1: with k, every choice after the first k is
            made with k - 1 picks pending, as with k parallel workers whose episodes
            take equal time (:mod:`evalloc.runtime.episodes`); 1 is sequential.

    Returns:
        The record of the generation, returns in the order they were observed.
    """
    e = population.max_pulls if budget is None else checks.integer(budget, "budget", low=1)
    if e > population.max_pulls:
        raise ValueError(f"budget must be in 1 .. {population.max_pulls}; got {budget}")
    table = population.rewards
    next_pull = [0] * population.n_arms

    def pull(i: int, start: Any) -> float:
        j = next_pull[i]
        next_pull[i] = j + 1
        return table.item(i, j)

    allocator.start(population.n_arms, e)
    compiled = None
    if workers == 1 and np.isfinite(table[:, :e]).all():
        # The allocator's compiled rule, when it has one: the same picks, many times
        # faster (statistical tests need thousands of simulated generations).
        from evalloc.runtime.compiled import table_allocation  # here: it compiles numba

        compiled = table_allocation(allocator, table, e, rng)
    if compiled is not None:
        rewards, choices = compiled
    else:
        rewards, choices = run_episodes(
            allocator, InlineEpisodes(pull, workers), [None] * e, rng, "the simulation"
        )
    best = population.best_arm
    return SimulationResult(
        true_means=population.means,
        choices=choices.astype(np.int64),
        rewards=rewards,
        estimates=allocator.estimates(),
        best_reward=float(table[best, :e].sum()),
    )


def top_k_shortfall(true_means: np.ndarray, estimated_means: np.ndarray, k: int) -> float:
    """Mean true value of the true top ``k`` minus that of the estimated top ``k``.

    Args:
        true_means: (K,) the arms' true means.
        estimated_means: (K,) estimates, NaN for unevaluated arms (ranked last).
        k: how many arms, 1 .. K.

    Returns:
        The shortfall, >= 0.
    """
    n = true_means.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must be in 1 .. {n}; got {k}")
    ranked = np.argsort(-_nan_last(estimated_means), kind="stable")
    true_top = np.sort(true_means)[-k:].mean()
    return float(true_top - true_means[ranked[:k]].mean())


def rank_agreement(true_means: np.ndarray, estimated_means: np.ndarray) -> float:
    """Kendall's tau-b (scipy) between true and estimated means, NaN estimates last."""
    from scipy.stats import kendalltau  # here: scipy.stats takes about 0.6 s to import

    return float(kendalltau(true_means, _nan_last(estimated_means)).statistic)


def _nan_last(x: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(x), -np.inf, x)


def _check_sizes(n_arms: int, budget: int) -> None:
    if n_arms < 1 or budget < 1:
        raise ValueError(f"need n_arms >= 1 and budget >= 1; got {n_arms} and {budget}")
