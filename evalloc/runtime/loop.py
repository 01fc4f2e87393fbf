"""The on-line loop: a searcher, an allocator and a domain, episode by episode.

Every episode of a run is real (Whiteson and Stone 2006, section 1): the loop records
the return of each one, in order, and which candidate ran it. Before every episode the
allocator chooses the candidate; after the generation's budget is spent the searcher is
told the allocator's estimates and breeds the next generation. At the end the final
generation's champion (its best estimate among evaluated candidates) is scored over
further episodes, the paper's off-line metric (section 5).

Randomness: one ``seed`` is split with ``numpy.random.SeedSequence`` into independent
streams for the allocator, the episodes and the champion's evaluation. The episodes of
a generation are drawn before it starts, so the j-th episode of a generation meets the
same start state (mountain car) or job stream (scheduling) whichever candidate runs
it: allocators compared with the same seed face common random numbers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evalloc import paper
from evalloc.allocators.base import EvaluationAllocator
from evalloc.core import checks
from evalloc.core.protocols import Searcher
from evalloc.core.records import Estimates, Prior
from evalloc.runtime.budget import BUDGETS, make_budget
from evalloc.runtime.compiled import GenerationRunner
from evalloc.runtime.episodes import InlineEpisodes, policy_episodes, run_episodes
from evalloc.runtime.workers import WorkerPool

#: A prior hook: ``hook(searcher, previous_estimates_or_None) -> Prior | None``.
PriorHook = Callable[[Searcher, Estimates | None], Prior | None]


@dataclass(frozen=True)
class GenerationSummary:
    """What one generation did; passed to the loop's callback as it ends."""

    generation: int
    mean_return: float  # mean return of this generation's episodes
    best_estimate: float  # highest estimated mean among evaluated candidates
    best_index: int  # that candidate's index in the generation
    counts: np.ndarray  # (K,), int64: episodes per candidate
    info: dict[str, float]  # the searcher's extras (NEAT: n_species, threshold)
    wall_seconds: float  # since the run started

    @property
    def episodes(self) -> int:
        """Episodes this generation spent (``e`` under the paper's fixed budget)."""
        return int(self.counts.sum())


@dataclass
class RunRecord:
    """Everything a run measured, in order.

    ``returns[t]`` is the return of the t-th episode of the run and ``choices[t]`` the
    index, within its generation, of the candidate that ran it; generation ``g`` spent
    episodes ``offsets[g] .. offsets[g + 1] - 1`` (:attr:`generation_offsets`): under
    the paper's fixed budget that is ``g * e ..``, under the adaptive budget each
    generation has its own length (:attr:`generation_episodes`).
    """

    returns: np.ndarray  # (N,), float64
    choices: np.ndarray  # (N,), int32
    generations: list[GenerationSummary]
    champion: Any  # the final champion's policy (a Network on the fast path)
    champion_returns: np.ndarray  # (champion_episodes,), float64
    episodes_per_generation: int  # e, or the adaptive budget's cap
    wall_seconds: float
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def online_mean_return(self) -> float:
        """Mean return per episode over the whole run (the on-line metric)."""
        return float(self.returns.mean())

    @property
    def champion_mean_return(self) -> float:
        """The final champion's mean return over its further episodes (off-line metric);
        NaN when the run scored no further episodes."""
        if self.champion_returns.size == 0:
            return math.nan
        return float(self.champion_returns.mean())

    @property
    def counts(self) -> np.ndarray:
        """(G, K) int64: episodes per candidate in every generation."""
        return np.stack([g.counts for g in self.generations])

    @property
    def generation_episodes(self) -> np.ndarray:
        """(G,) int64: episodes each generation spent."""
        return np.array([g.episodes for g in self.generations], dtype=np.int64)

    @property
    def generation_offsets(self) -> np.ndarray:
        """(G + 1,) int64: generation g spent episodes ``offsets[g] .. offsets[g + 1] - 1``."""
        offsets = np.zeros(len(self.generations) + 1, dtype=np.int64)
        np.cumsum(self.generation_episodes, out=offsets[1:])
        return offsets


def run_online(
    searcher: Searcher,
    allocator: EvaluationAllocator,
    domain: Any,
    generations: int | None,
    episodes_per_generation: int,
    seed: int,
    champion_episodes: int = paper.CHAMPION_EPISODES,
    callback: Callable[[GenerationSummary], None] | None = None,
    prior: PriorHook | None = None,
    episode_workers: int = 1,
    pool: WorkerPool | None = None,
    compiled: bool = True,
    budget: str = "fixed",
    total_episodes: int | None = None,
) -> RunRecord:
    """Run on-line policy search and record every episode.

    Args:
        searcher: proposes candidates (ask) and learns from estimates (tell).
        allocator: chooses which candidate runs each episode.
        domain: has ``n_inputs``, ``n_outputs``, ``draw_starts(rng, n)`` and
            ``episode(policy, start) -> (return, length)``
            (:class:`~evalloc.core.protocols.EpisodeDomain`); the built-in domains
            (``evalloc.domains``) and the general gymnasium path both do.
        generations: number of generations, at least 1 (``budget="fixed"``); None with
            ``budget="adaptive"``, where the rule decides how many.
        episodes_per_generation: the per-generation budget ``e``, at least 1; with
            ``budget="adaptive"`` the longest a generation may run.
        seed: seeds the allocator, the episodes and the champion's evaluation (the
            searcher carries its own generator).
        champion_episodes: further episodes for the final champion (0 skips it).
        callback: called with each generation's summary as it ends.
        prior: builds each generation's prior for ``allocator.start`` from the searcher
            (after ``ask``) and the previous generation's estimates (``None`` in the
            first generation); see :mod:`evalloc.priors`. Without it, no prior.
        episode_workers: k, the episodes in flight (:mod:`evalloc.runtime.episodes`):
            1 is the paper's sequential loop; with k the allocator makes each choice
            with k - 1 picks pending. Part of what decides the numbers.
        pool: a :class:`~evalloc.runtime.workers.WorkerPool` of ``episode_workers``
            workers to run the episodes on; ``None`` runs them in this process. The
            numbers are the same either way.
        compiled: with one episode in flight in this process, generations that
            :class:`~evalloc.runtime.compiled.GenerationRunner` supports (the paper's
            four allocators, network policies, the built-in domains) run in one
            compiled call, with the same records bit for bit; False always runs the
            readable loop of :func:`~evalloc.runtime.episodes.run_episodes` (slower).
        budget: ``"fixed"`` (the paper's protocol: ``generations`` x ``e``) or
            ``"adaptive"`` (:class:`~evalloc.runtime.budget.AdaptiveBudget`: a total
            of ``total_episodes``, each generation ended by its rule, in chunks of one
            episode per candidate; the chunks' starts are drawn chunk by chunk, and
            with k episode workers each chunk's episodes are all collected before the
            rule is asked).
        total_episodes: the run's on-line episodes with ``budget="adaptive"``; with
            ``"fixed"`` optional, and then it must equal ``generations`` x ``e``.

    Returns:
        The run record.

    Raises:
        ValueError: for a searcher, allocator or domain that is not one (a name,
            say), counts that are not positive integers, an adaptive budget without a
            total or below one generation's warm-up, a policy whose inputs or outputs
            do not fit the domain, or a non-finite episode return (the message names
            the generation, episode and candidate).
    """
    _check_parts(searcher, allocator, domain, callback, prior)
    seed = checks.integer(seed, "seed", low=0)
    e = checks.integer(episodes_per_generation, "episodes_per_generation", low=1)
    checks.one_of(budget, "budget", BUDGETS)
    if budget == "fixed" and generations is None and total_episodes is not None:
        total_episodes = checks.integer(total_episodes, "total_episodes", low=1)
        if total_episodes % e:
            raise ValueError(
                f"with budget='fixed', total_episodes ({total_episodes:,}) must be a "
                f"multiple of episodes_per_generation ({e:,})"
            )
        generations = total_episodes // e
    elif budget == "fixed" and generations is not None and total_episodes is not None:
        if checks.integer(total_episodes, "total_episodes", low=1) != generations * e:
            raise ValueError(
                f"total_episodes ({total_episodes:,}) must equal generations x "
                f"episodes_per_generation ({generations:,} x {e:,}) with budget='fixed'"
            )
    spending = make_budget(
        budget,
        generations=generations,
        episodes_per_generation=e,
        total_episodes=total_episodes,
    )
    champion_episodes = checks.integer(champion_episodes, "champion_episodes", low=0)
    k = checks.integer(episode_workers, "episode_workers", low=1)
    if pool is not None and pool.workers != k:
        raise ValueError(
            f"the pool has {pool.workers} workers but episode_workers={k}; they must agree"
        )
    allocator_rng, episode_rng, champion_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(3)
    )
    fast = GenerationRunner(domain) if checks.boolean(compiled, "compiled") else None
    if pool is not None or k > 1:
        fast = None  # the compiled loop is the sequential loop of one process
    returns = np.empty(spending.total_episodes)
    choices = np.empty(spending.total_episodes, dtype=np.int32)
    summaries: list[GenerationSummary] = []
    began = time.perf_counter()
    best_policy: Any = None
    previous: Estimates | None = None
    offset = 0

    g = 0
    while not spending.exhausted:
        candidates = searcher.ask()
        policies = [searcher.policy(c) for c in candidates]
        _check_policies(policies, domain)
        generation_prior = prior(searcher, previous) if prior is not None else None
        generation_budget = spending.start_generation(len(candidates), generation_prior)
        allocator.start(len(candidates), generation_budget, prior=generation_prior)
        first = offset
        runner: Any = None
        while (n := spending.next_chunk(allocator)) > 0:
            # Fixed budget: one chunk of e, its starts drawn at once, as always.
            starts = domain.draw_starts(episode_rng, n)
            if fast is not None and fast.supports(policies, allocator, n):
                chunk_returns, chunk_choices = fast(policies, allocator, starts, allocator_rng)
            else:
                if runner is None and pool is None:
                    runner = InlineEpisodes(policy_episodes(domain, policies), k)
                elif runner is None and pool is not None:
                    pool.load(policies)  # once per generation, whatever its chunks
                    runner = pool
                chunk_returns, chunk_choices = run_episodes(
                    allocator, runner, starts, allocator_rng, f"generation {g}"
                )
            returns[offset : offset + n] = chunk_returns
            choices[offset : offset + n] = chunk_choices
            offset += n
            spending.spend(n)
        spending.end_generation(allocator)
        estimates = allocator.estimates()
        evaluated = estimates.count > 0
        best = int(np.flatnonzero(evaluated)[np.argmax(estimates.mean[evaluated])])
        best_policy = policies[best]
        searcher.tell(estimates)
        previous = estimates
        summary = GenerationSummary(
            generation=g,
            mean_return=float(returns[first:offset].mean()),
            best_estimate=float(estimates.mean[best]),
            best_index=best,
            counts=estimates.count.copy(),
            info=dict(searcher.info()),
            wall_seconds=time.perf_counter() - began,
        )
        summaries.append(summary)
        if callback is not None:
            callback(summary)
        g += 1

    champion_returns = evaluate_policy(domain, best_policy, champion_episodes, champion_rng)
    return RunRecord(
        returns=returns,
        choices=choices,
        generations=summaries,
        champion=best_policy,
        champion_returns=champion_returns,
        episodes_per_generation=e,
        wall_seconds=time.perf_counter() - began,
    )


def evaluate_policy(
    domain: Any, policy: Any, n_episodes: int, rng: np.random.Generator
) -> np.ndarray:
    """Returns of ``policy`` over ``n_episodes`` fresh episodes of ``domain``."""
    if n_episodes == 0:
        return np.zeros(0)
    starts = domain.draw_starts(rng, n_episodes)
    batch = getattr(domain, "episodes", None)
    if batch is not None:
        return np.asarray(batch(policy, starts)[0], dtype=np.float64)
    return np.array([domain.episode(policy, s)[0] for s in starts], dtype=np.float64)


def _check_parts(searcher: Any, allocator: Any, domain: Any, *hooks: Any) -> None:
    """Refuse, in one line, a name or another object where a part of the loop belongs."""
    if not all(callable(getattr(searcher, m, None)) for m in ("ask", "tell", "policy")):
        raise ValueError(
            "searcher must have ask(), tell() and policy() (e.g. evalloc.searchers."
            f"make_searcher(name, domain, population, rng)), got {searcher!r}"
        )
    checks.instance(
        allocator,
        "allocator",
        EvaluationAllocator,
        "an EvaluationAllocator (e.g. evalloc.allocators.make_allocator(name))",
    )
    if not (
        callable(getattr(domain, "draw_starts", None))
        and callable(getattr(domain, "episode", None))
        and hasattr(domain, "n_inputs")
        and hasattr(domain, "n_outputs")
    ):
        raise ValueError(
            "domain must have draw_starts(), episode(), n_inputs and n_outputs (e.g. "
            f"evalloc.domains.get_domain(name)), got {domain!r}"
        )
    for name, hook in zip(("callback", "prior"), hooks, strict=True):
        if hook is not None and not callable(hook):
            raise ValueError(f"{name} must be callable or None, got {hook!r}")


def _check_policies(policies: list[Any], domain: Any) -> None:
    """Fail before any episode when a network does not fit the domain."""
    for policy in policies:
        check_io = getattr(policy, "check_io", None)
        if check_io is not None:
            check_io(domain.n_inputs, domain.n_outputs, f"the {domain.name} domain")
