"""One generation of on-line evaluation, for loops that someone else owns.

The body of the drop-in pattern (Whiteson and Stone 2006, section 3): before every
episode the allocator picks a candidate, the episode runs, its return is observed;
after ``budget`` episodes the allocator's estimates go back to the optimizer::

    X = es.ask()
    estimates, returns = run_generation(alloc, [to_network(x) for x in X], domain, e, rng)
    es.tell(X, list(-ranked_fitness(estimates.mean, estimates.count)))

With a total budget instead of ``e``, the budget decides when each generation ends
(:class:`evalloc.runtime.budget.AdaptiveBudget`, docs/design.md)::

    budget = AdaptiveBudget(total_episodes=16_000, cap=400)
    while not budget.exhausted:
        X = es.ask()
        estimates, returns = run_generation(alloc, [to_network(x) for x in X], domain,
                                            budget, rng)
        es.tell(X, list(-ranked_fitness(estimates.mean, estimates.count)))
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from evalloc.allocators.base import EvaluationAllocator
from evalloc.core.records import Estimates
from evalloc.runtime.budget import AdaptiveBudget, spend_generation
from evalloc.runtime.episodes import run_inline

#: A generation's starts: an array, one per episode, or ``draw(n)`` giving the next n.
Starts = np.ndarray | Callable[[int], np.ndarray] | None


def run_generation(
    allocator: EvaluationAllocator,
    policies: Sequence[Any],
    domain: Any,
    budget: int | AdaptiveBudget,
    rng: np.random.Generator,
    starts: Starts = None,
) -> tuple[Estimates, np.ndarray]:
    """Spend one generation's episodes on ``policies`` as ``allocator`` chooses.

    Args:
        allocator: chooses the candidate of every episode; restarted here.
        policies: what ``domain.episode`` runs, one per candidate.
        domain: has ``draw_starts(rng, n)`` and ``episode(policy, start)``.
        budget: episodes this generation, at least 1; or an
            :class:`~evalloc.runtime.budget.AdaptiveBudget`, which decides how many
            (call it while ``not budget.exhausted``).
        rng: the allocator's randomness, and the episodes' unless ``starts`` is given.
        starts: the generation's episode starts (``domain.draw_starts``), one per
            episode; pass them from a separate generator so that allocators compared
            with the same seeds meet the same episodes. With an adaptive budget, a
            function ``draw(n)`` giving the next ``n`` starts (e.g.
            ``lambda n: domain.draw_starts(episode_rng, n)``), since the number of
            episodes is not known beforehand.

    Returns:
        The allocator's estimates and the (episodes,) float64 returns in episode order.

    Raises:
        ValueError: for an empty population, ``starts`` of the wrong length, or a
            non-finite return (the allocator names the candidate).
    """
    if len(policies) == 0:
        raise ValueError("run_generation needs at least one policy")
    if isinstance(budget, AdaptiveBudget):
        draw = _drawer(starts, domain, rng)

        def spend(n: int) -> np.ndarray:
            return run_inline(domain, policies, allocator, draw(n), rng)[0]

        returns = spend_generation(budget, allocator, len(policies), spend)
        return allocator.estimates(), returns
    given: Any = starts(budget) if callable(starts) else starts
    allocator.start(len(policies), budget)
    if given is None:
        given = domain.draw_starts(rng, budget)
    elif len(given) != budget:
        raise ValueError(f"starts has {len(given)} entries; one per episode ({budget}) needed")
    returns, _ = run_inline(domain, policies, allocator, given, rng)
    return allocator.estimates(), returns


def _drawer(starts: Starts, domain: Any, rng: np.random.Generator) -> Callable[[int], Any]:
    """``draw(n)``: the next n starts, from the caller's function or from ``rng``."""
    if starts is None:
        return lambda n: domain.draw_starts(rng, n)
    if callable(starts):
        return starts
    raise ValueError(
        "with an AdaptiveBudget the number of episodes is decided as they run: give "
        "starts as a function draw(n) -> the next n starts (or None), not an array"
    )
