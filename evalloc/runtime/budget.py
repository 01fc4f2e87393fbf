"""A run's total episode budget, and when each generation ends.

The paper's protocol gives every generation the same number of episodes ``e``
(:class:`FixedBudget`). :class:`AdaptiveBudget` instead gives the run a total ``N`` and
ends each generation by a rule, ``e`` being only its cap: the rule asks, every few
episodes, whether the allocator's best candidate is still worth more per episode than a
new generation would be (docs/design.md, "When a generation ends", derives it).

Both are *loop-level* objects: :func:`evalloc.runtime.run_online` (its compiled path, its
Python path and its episode workers alike) and the drop-in adapters spend a started
generation in chunks and ask the budget after each one::

    budget = AdaptiveBudget(total_episodes=16_000, cap=400)
    while not budget.exhausted:
        candidates = searcher.ask()
        allocator.start(len(candidates), budget.start_generation(len(candidates)))
        while (n := budget.next_chunk(allocator)) > 0:
            for _ in range(n):
                i = allocator.select(rng)
                allocator.observe(i, run_episode(candidates[i]))
            budget.spend(n)
        budget.end_generation(allocator)
        searcher.tell(allocator.estimates())

A generation starts only when at least one warm-up (one episode per candidate) is left;
when ending the current generation would leave less than that, the current generation
keeps the remainder (it then runs past its cap by less than a warm-up), so a run spends
exactly ``N`` episodes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from evalloc.allocators.base import EvaluationAllocator
from evalloc.core import checks
from evalloc.core.records import Prior

#: The budget kinds a run can name (``RunConfig.budget``, ``--budget``).
BUDGETS = ("fixed", "adaptive")


class FixedBudget:
    """The paper's protocol: ``generations`` generations of ``e`` episodes each.

    Args:
        generations: generations in the run, at least 1.
        episodes_per_generation: ``e``, at least 1.
    """

    def __init__(self, generations: int, episodes_per_generation: int) -> None:
        self.generations = checks.integer(generations, "generations", low=1)
        self.e = checks.integer(episodes_per_generation, "episodes_per_generation", low=1)
        self.total_episodes = self.generations * self.e
        self.spent = 0
        self._started = 0
        self._in_generation = 0

    @property
    def exhausted(self) -> bool:
        """Whether the run has no generation left."""
        return self._started >= self.generations

    def start_generation(self, n_candidates: int, prior: Prior | None = None) -> int:
        """The allocator's budget for the next generation: ``e``."""
        self._started += 1
        self._in_generation = 0
        return self.e

    def next_chunk(self, allocator: EvaluationAllocator) -> int:
        """The whole generation in one chunk, then 0."""
        return 0 if self._in_generation else self.e

    def spend(self, n: int) -> None:
        """Count ``n`` episodes of the current generation as spent."""
        self.spent += n
        self._in_generation += n

    def end_generation(self, allocator: EvaluationAllocator) -> None:
        """Nothing to learn: every generation is the same length."""


class AdaptiveBudget:
    """A total of ``total_episodes`` episodes; each generation ends by a rule, at most
    ``cap`` episodes long (plus a final remainder shorter than a warm-up).

    The rule (docs/design.md, "When a generation ends", derives it): after the warm-up
    and a second round, and then after every further round of one episode per
    candidate, end the generation
    when breeding costs no more than a generation gains. The cost is the incumbent's
    lead over the mean child (its estimate shrunk by the noise it carries) lost during a
    new generation's warm-up and to its misidentification of the best child; the gain is
    the improvement of a generation's mean value per generation over the later half of
    the run so far. Everything is in reward units, computed from the returns (and the
    prior, when the run has one), so an affine change ``a r + b`` (a > 0) of the returns
    changes no decision, and nothing is tuned per domain or searcher.

    Args:
        total_episodes: ``N``, the run's on-line episodes, at least 1.
        cap: the longest a generation may run (``--episodes-per-generation``), >= 1.

    Raises:
        ValueError: for counts that are not positive integers.
    """

    def __init__(self, total_episodes: int, cap: int) -> None:
        self.total_episodes = checks.integer(total_episodes, "total_episodes", low=1)
        self.cap = checks.integer(cap, "cap", low=1, why="the longest generation")
        self.spent = 0
        self.generations = 0  # generations started
        self._n = 0  # candidates in the current generation
        self._budget = 0  # the allocator's budget for it
        self._in_generation = 0  # episodes spent in it
        self._prior: Prior | None = None
        self._noise: float = math.nan  # the last generation's pooled noise, or NaN
        self._means: list[float] = []  # each ended generation's mean value estimate

    @property
    def remaining(self) -> int:
        """Episodes of the run not yet spent."""
        return self.total_episodes - self.spent

    @property
    def exhausted(self) -> bool:
        """Whether the run has spent its episodes."""
        return self.remaining <= 0

    def check_population(self, n_candidates: int) -> None:
        """Refuse a population whose warm-up (one episode each) does not fit.

        Raises:
            ValueError: when ``total_episodes`` or ``cap`` is below ``n_candidates``.
        """
        for name, value in (("total_episodes", self.total_episodes), ("cap", self.cap)):
            if value < n_candidates:
                flag = (
                    "--total-episodes"
                    if name == "total_episodes"
                    else ("--episodes-per-generation")
                )
                raise ValueError(
                    f"the adaptive budget needs {name} ({value:,}) of at least one "
                    f"generation's warm-up, one episode for each of its {n_candidates:,} "
                    f"candidates; raise {flag} or lower --population"
                )

    def start_generation(self, n_candidates: int, prior: Prior | None = None) -> int:
        """Begin a generation; returns the allocator's budget for it.

        That is ``cap``, or what remains of the run when that is less, or all that
        remains when the generation after this one could not fit its warm-up.

        Args:
            n_candidates: K, the generation's candidates.
            prior: the generation's prior (the distribution of a child's value), if any.
        """
        k = checks.integer(n_candidates, "n_candidates", low=1)
        if self.exhausted:
            raise RuntimeError("the adaptive budget is spent; no generation can start")
        if self.generations == 0:
            self.check_population(k)
        budget = min(self.cap, self.remaining)
        if self.remaining - budget < k:
            budget = self.remaining  # the last generation keeps the tail
        self.generations += 1
        self._n, self._budget, self._in_generation = k, budget, 0
        self._prior = prior
        return budget

    def next_chunk(self, allocator: EvaluationAllocator) -> int:
        """Episodes to spend before asking again; 0 ends the generation.

        The first two chunks are the warm-up and a second round (one episode per
        candidate each), spent without asking the rule; each later one is again one per
        candidate, or what the generation's budget has left.
        """
        left = self._budget - self._in_generation
        if left <= 0:
            return 0
        if self._in_generation < 2 * self._n:
            # Two rounds first: the rule then reads this generation's own noise, and the
            # searcher never selects on one episode per candidate (docs/design.md).
            return min(self._n, left)
        after = self.remaining
        if after >= self._n and self.should_end_generation(allocator):
            return 0
        return min(self._n, left)

    def spend(self, n: int) -> None:
        """Count ``n`` episodes of the current generation as spent."""
        self.spent += n
        self._in_generation += n

    def end_generation(self, allocator: EvaluationAllocator) -> None:
        """Learn from the generation that just ended: its noise and its mean value."""
        stats = allocator.stats
        pooled = stats.pooled_std()
        if not math.isnan(pooled):
            self._noise = pooled
        evaluated = stats.count > 0
        if evaluated.any():
            self._means.append(float(stats.mean[evaluated].mean()))

    def should_end_generation(self, allocator: EvaluationAllocator) -> bool:
        """Whether the current generation should end now (docs/design.md derives it).

        Reads the allocator's running statistics; changes nothing.
        """
        stats = allocator.stats
        evaluated = stats.count > 0
        if evaluated.sum() < 2:
            return False
        sigma = stats.pooled_std()
        if math.isnan(sigma):
            sigma = self._noise  # the noise of a domain carries over between generations
        if math.isnan(sigma):
            return False  # first generation, no within-candidate spread yet: keep going
        counts = stats.count[evaluated].astype(np.float64)
        means = stats.mean[evaluated]
        centre, spread = self._child_distribution(means, counts, sigma)
        # The incumbent: the best posterior mean (estimates shrunk toward the centre).
        weight = spread**2 / (spread**2 + sigma**2 / counts) if spread > 0 else 0 * counts
        lead = float(np.max(weight * (means - centre)))  # incumbent - mean child
        drift = self._drift()
        if drift is None:
            return True  # too early to know how fast breeding improves: learn it
        # A new generation as long as this one so far (L episodes) earns the mean child
        # plus the drift over its warm-up, then the best-measured child: the incumbent's
        # lead times the share of it that L / K episodes per child identify.
        length, k = self._in_generation, self._n
        identified = spread / math.sqrt(spread**2 + sigma**2 * k / length) if spread else 0.0
        cost = lead * (1.0 - identified * (length - k) / length)
        # Breed when that beats the incumbent; at a tie breeding costs nothing.
        return cost <= drift

    def _drift(self) -> float | None:
        """The improvement per generation of a generation's mean value, over the later
        half of the generations ended so far (None before two have ended): recent enough
        to fall as the search converges, long enough not to follow one generation."""
        means = self._means
        if len(means) < 2:
            return None
        first = len(means) // 2 if len(means) >= 4 else 0
        return (means[-1] - means[first]) / (len(means) - 1 - first)

    def _child_distribution(
        self, means: np.ndarray, counts: np.ndarray, sigma: float
    ) -> tuple[float, float]:
        """(mean, std) of a child's true value: the prior's, when the generation has one
        that knows something, else the method of moments on this generation's means."""
        prior = self._prior
        if prior is not None and prior.known.any():
            m, s = prior.mean[prior.known], prior.std[prior.known]
            return float(m.mean()), float(math.sqrt(float(np.mean(s**2)) + float(m.var())))
        centre = float(means.mean())
        between = float(means.var(ddof=1)) - sigma**2 * float(np.mean(1.0 / counts))
        return centre, math.sqrt(max(between, 0.0))


def spend_generation(
    budget: AdaptiveBudget | FixedBudget,
    allocator: EvaluationAllocator,
    n_candidates: int,
    spend_chunk: Callable[[int], np.ndarray],
    prior: Prior | None = None,
) -> np.ndarray:
    """One generation of a budget, for loops that someone else owns (the adapters).

    Starts ``allocator`` for ``n_candidates`` with the budget's allocation for this
    generation, then calls ``spend_chunk(n)`` (which must run ``n`` episodes on the
    started allocator and return their returns) until the budget ends the generation.

    Returns:
        The generation's returns, in episode order.
    """
    allocator.start(n_candidates, budget.start_generation(n_candidates, prior), prior=prior)
    parts = []
    while (n := budget.next_chunk(allocator)) > 0:
        parts.append(np.asarray(spend_chunk(n), dtype=np.float64))
        budget.spend(n)
    budget.end_generation(allocator)
    return np.concatenate(parts)


def make_budget(
    kind: str,
    *,
    generations: int | None,
    episodes_per_generation: int,
    total_episodes: int | None,
) -> Any:
    """The budget a run names: :class:`FixedBudget` or :class:`AdaptiveBudget`.

    Raises:
        ValueError: for an unknown kind, or counts that do not fit it (adaptive needs a
            total and derives the generations; fixed needs generations).
    """
    checks.one_of(kind, "budget", BUDGETS)
    if kind == "fixed":
        if generations is None:
            raise ValueError("budget='fixed' needs generations")
        return FixedBudget(generations, episodes_per_generation)
    if total_episodes is None:
        raise ValueError(
            "budget='adaptive' needs total_episodes (--total-episodes N): the run's "
            "on-line episodes, which the rule divides into generations"
        )
    if generations is not None:
        raise ValueError(
            "with budget='adaptive' the number of generations follows from the rule; give "
            "total_episodes and episodes_per_generation (the cap), not generations"
        )
    return AdaptiveBudget(total_episodes, episodes_per_generation)
