"""The runtime: the on-line loop, its one loop body, and the workers that run episodes.

- :func:`run_online` (:mod:`evalloc.runtime.loop`): a searcher, an allocator and a
  domain, generation by generation, every episode recorded;
- :func:`run_episodes` (:mod:`evalloc.runtime.episodes`): the loop body every caller
  shares (select, episode, observe), with the episodes run in this process
  (:class:`InlineEpisodes`) or on a :class:`WorkerPool`
  (:mod:`evalloc.runtime.workers`);
- :class:`GenerationRunner` (:mod:`evalloc.runtime.compiled`): the sequential loop of
  the paper's four allocators on the built-in domains in one compiled call, the same
  records bit for bit as :func:`run_inline`, the readable reference;
- :class:`AdaptiveBudget` (:mod:`evalloc.runtime.budget`): a run's total episodes,
  each generation ended by a rule (:class:`FixedBudget`: the paper's ``e`` each).
"""

from evalloc.runtime.budget import BUDGETS, AdaptiveBudget, FixedBudget
from evalloc.runtime.compiled import GenerationRunner
from evalloc.runtime.episodes import InlineEpisodes, policy_episodes, run_episodes, run_inline
from evalloc.runtime.loop import (
    GenerationSummary,
    PriorHook,
    RunRecord,
    evaluate_policy,
    run_online,
)
from evalloc.runtime.workers import EPISODE_POOLS, POOLS, WorkerPool

__all__ = [
    "BUDGETS",
    "EPISODE_POOLS",
    "POOLS",
    "AdaptiveBudget",
    "FixedBudget",
    "GenerationRunner",
    "GenerationSummary",
    "InlineEpisodes",
    "PriorHook",
    "RunRecord",
    "WorkerPool",
    "evaluate_policy",
    "policy_episodes",
    "run_episodes",
    "run_inline",
    "run_online",
]
