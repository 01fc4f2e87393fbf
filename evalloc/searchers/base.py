"""The searcher contract: ask for a generation, tell it the estimates, compile a policy.

Every policy-search method in evalloc (NEAT, CMA-ES, the evolution strategy, and the
adapter around any ask/tell optimizer) honours this contract, so the on-line loop and
the experiment runner drive them all the same way::

    candidates = searcher.ask()
    policies = [searcher.policy(c) for c in candidates]
    allocator.start(len(candidates), budget=episodes_per_generation)
    for _ in range(episodes_per_generation):
        i = allocator.select(rng)
        allocator.observe(i, domain.episode(policies[i], start)[0])
    searcher.tell(allocator.estimates())

Searchers maximize. Signs are flipped only inside adapters of minimizing libraries.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from evalloc.allocators.base import Estimates


class Searcher(ABC):
    """A policy-search method seen through ask/tell.

    ``ask`` returns the same candidates until ``tell`` is called; ``tell`` receives the
    allocator's estimates for those candidates in the same order. Candidates with no
    episode (count 0) must rank below every evaluated one.
    """

    @abstractmethod
    def ask(self) -> list[Any]:
        """This generation's candidates."""

    @abstractmethod
    def tell(self, estimates: Estimates) -> None:
        """Report the fitness estimates of the candidates from :meth:`ask`, in order."""

    @abstractmethod
    def policy(self, candidate: Any) -> Any:
        """What a domain runs for ``candidate``: a :class:`~evalloc.networks.Network`
        for the compiled kernels, or any callable for the general gymnasium path."""

    def info(self) -> dict[str, float]:
        """Per-generation extras for the run record (e.g. NEAT's species count)."""
        return {}


def ranked_fitness(mean: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Means with every unevaluated candidate placed strictly below all evaluated ones.

    A finite stand-in rather than ``-inf`` because minimizing libraries (pycma) take
    the negation and need finite values.

    Args:
        mean: (K,) estimated means; entries where ``count == 0`` are ignored.
        count: (K,) episodes per candidate.

    Returns:
        (K,) float64 fitness to maximize.
    """
    fitness = np.array(mean, dtype=np.float64)
    evaluated = np.asarray(count) > 0
    if not evaluated.any():
        return np.zeros_like(fitness)
    lo, hi = fitness[evaluated].min(), fitness[evaluated].max()
    fitness[~evaluated] = lo - max(1.0, hi - lo)
    return fitness
