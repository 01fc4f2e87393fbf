"""DEAP 1.4: on-line allocation in place of ``toolbox.map(toolbox.evaluate, population)``.

A DEAP loop (``algorithms.eaSimple``, a hand-written GA, or ``deap.cma.Strategy`` with
``toolbox.generate``/``toolbox.update``) evaluates a generation with::

    fitnesses = toolbox.map(toolbox.evaluate, population)
    for ind, fit in zip(population, fitnesses):
        ind.fitness.values = fit

where ``toolbox.evaluate`` typically averages a fixed number of noisy episodes.
:func:`evaluate_population` replaces those lines: an allocator chooses, before every
episode of the generation's budget, which individual runs it (Whiteson and Stone 2006,
section 3), and each individual's fitness becomes its estimated mean return, with
individuals that got no episode ranked below every evaluated one
(:func:`evalloc.searchers.base.ranked_fitness`)::

    estimates, returns = evaluate_population(population, episode, alloc, 2_000, rng,
                                             starts=domain.draw_starts(episode_rng, 2_000))

Evaluate the whole population every generation, not only the individuals whose
fitness DEAP marks invalid: on-line, a kept individual's episodes count too, and the
allocator can only favour an individual it sees. DEAP is imported here only
(``import evalloc`` does not need it); the fitness class must maximize a single
objective (``creator.create("FitnessMax", base.Fitness, weights=(1.0,))``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from evalloc.allocators.base import Estimates, EvaluationAllocator
from evalloc.core import checks
from evalloc.runtime.budget import AdaptiveBudget, spend_generation
from evalloc.runtime.episodes import InlineEpisodes, run_episodes
from evalloc.searchers.base import ranked_fitness


def evaluate_population(
    population: Sequence[Any],
    episode: Callable[[Any, Any], float],
    allocator: EvaluationAllocator,
    budget: int | AdaptiveBudget,
    rng: np.random.Generator,
    *,
    starts: Sequence[Any] | np.ndarray | Callable[[int], Any] | None = None,
    to_policy: Callable[[Any], Any] | None = None,
) -> tuple[Estimates, np.ndarray]:
    """Spend one generation's episodes over ``population`` and set every fitness.

    Args:
        population: DEAP individuals whose ``fitness`` maximizes one objective
            (positive weight); each gets ``ind.fitness.values = (estimate,)``.
        episode: ``episode(policy, start) -> return`` runs one real episode, e.g.
            ``lambda net, s: domain.episode(net, s)[0]``.
        allocator: chooses the individual of every episode; restarted here.
        budget: episodes this generation, at least 1; or an
            :class:`~evalloc.runtime.budget.AdaptiveBudget`, which ends the
            generation by its rule (call this while ``not budget.exhausted``).
        rng: the allocator's randomness, and the default starts' (see ``starts``).
        starts: what ``episode`` receives as ``start``, one per episode in order
            (e.g. ``domain.draw_starts(episode_rng, budget)``); draw them from a
            generator of their own so that allocators compared with the same seeds
            meet the same episodes. Default: ``budget`` integer seeds drawn from
            ``rng`` (for ``env.reset(seed=start)``). With an adaptive budget, a
            function ``draw(n)`` giving the next ``n`` starts (or None).
        to_policy: turns an individual into what ``episode`` runs, once per
            generation (e.g. compiling a network); default the individual itself.

    Returns:
        The allocator's estimates (in population order) and the (budget,) float64
        returns in episode order (the on-line record).

    Raises:
        ValueError: for an empty population, a fitness that does not maximize one
            objective, starts of the wrong length, or a non-finite return (naming
            the episode and the individual).
    """
    if len(population) == 0:
        raise ValueError("evaluate_population needs at least one individual")
    checks.instance(allocator, "allocator", EvaluationAllocator, "an evalloc EvaluationAllocator")
    adaptive = isinstance(budget, AdaptiveBudget)
    if not adaptive:
        budget = checks.integer(budget, "budget", low=1)
    rng = checks.generator(rng)
    for ind in population:
        weights = getattr(getattr(ind, "fitness", None), "weights", None)
        if weights is None or len(weights) != 1 or not weights[0] > 0:
            raise ValueError(
                "every individual needs a fitness that maximizes one objective, e.g. "
                "creator.create('FitnessMax', base.Fitness, weights=(1.0,)); got weights "
                f"{weights!r}"
            )

    def seeds(n: int) -> np.ndarray:
        return rng.integers(0, np.iinfo(np.int64).max, size=n, dtype=np.int64)

    policies = [to_policy(ind) for ind in population] if to_policy else list(population)
    runner = InlineEpisodes(lambda i, start: float(episode(policies[i], start)))
    where = "the population's evaluation"
    if adaptive:
        if starts is not None and not callable(starts):
            raise ValueError(
                "with an AdaptiveBudget give starts as a function draw(n) -> the next n "
                "starts (or None): the number of episodes is decided as they run"
            )
        draw = seeds if starts is None else starts

        def spend(n: int) -> np.ndarray:
            return run_episodes(allocator, runner, draw(n), rng, where)[0]

        returns = spend_generation(budget, allocator, len(policies), spend)  # type: ignore[arg-type]
    else:
        count = int(budget)  # type: ignore[arg-type]  # an int: checked above
        given: Any = starts(count) if callable(starts) else starts
        if given is None:
            given = seeds(count)
        elif len(given) != count:
            raise ValueError(f"starts has {len(given)} entries; one per episode ({count}) needed")
        allocator.start(len(policies), count)
        returns, _ = run_episodes(allocator, runner, given, rng, where)
    estimates = allocator.estimates()
    fitness = ranked_fitness(estimates.mean, estimates.count)
    for ind, f in zip(population, fitness, strict=True):
        ind.fitness.values = (float(f),)
    return estimates, returns
