"""Reproduction: explicit fitness sharing, offspring per species, parents, children.

Whiteson and Stone 2006, section 2.3 and Appendix A, with Stanley's usual rules
(Stanley and Miikkulainen 2002, sections 3.3 and 4.1; Stanley's NEAT C++):

1. Fitness is shifted to be positive (:func:`shifted_fitness`); genomes without an
   episode get 0, below every evaluated genome.
2. Explicit fitness sharing: a genome's adjusted fitness is its shifted fitness divided
   by the size of its species. A species that has not improved for ``dropoff_age``
   generations has it multiplied by ``dropoff_penalty``, unless it holds the
   population's champion.
3. Each species breeds offspring in proportion to its summed adjusted fitness
   (:func:`offspring_counts`; largest remainders keep the population size exact).
4. Within a species only the best ``floor(survival_threshold * size) + 1`` members
   (Stanley's C++) may be parents. A species of more than ``elitism_min_members``
   keeps its champion unchanged. Each other child comes from mutation alone
   (``mutate_only_prob``) or from crossover of two parents, the second drawn from
   another species (its champion) at the interspecies mating rate; a crossover child
   is also mutated unless it falls in ``mate_only_prob``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from evalloc.searchers.neat.config import NEATConfig
from evalloc.searchers.neat.genome import Genome, crossover, mutate
from evalloc.searchers.neat.innovation import InnovationTracker
from evalloc.searchers.neat.species import Species


def shifted_fitness(raw: np.ndarray, config: NEATConfig) -> np.ndarray:
    """Fitness made positive for sharing: ``f - min(f) + eps`` over evaluated genomes.

    ``eps`` is ``config.fitness_shift`` times the spread ``max(f) - min(f)``, so the
    result does not depend on the scale of the returns (mountain car and scheduling
    differ by two orders of magnitude); when every evaluated genome has the same
    fitness they all get 1.

    Args:
        raw: (K,) estimated fitness, NaN for genomes without an episode.
        config: supplies ``fitness_shift``.

    Returns:
        (K,) float64: > 0 for evaluated genomes, 0 for the others; all 1 when none
        was evaluated (nothing to choose between).
    """
    evaluated = ~np.isnan(raw)
    if not evaluated.any():
        return np.ones_like(raw)
    lo, hi = raw[evaluated].min(), raw[evaluated].max()
    eps = config.fitness_shift * (hi - lo) if hi > lo else 1.0
    return np.where(evaluated, raw - lo + eps, 0.0)


def offspring_counts(shares: np.ndarray, total: int) -> np.ndarray:
    """Split ``total`` offspring in proportion to ``shares`` (largest remainders).

    Args:
        shares: (S,) summed adjusted fitness per species, >= 0 with a positive sum.
        total: the population size.

    Returns:
        (S,) int64 counts summing to exactly ``total``.
    """
    quotas = shares / shares.sum() * total
    counts = np.floor(quotas).astype(np.int64)
    short = total - int(counts.sum())
    counts[np.argsort(counts - quotas, kind="stable")[:short]] += 1  # largest remainders
    return counts


def reproduce(
    population: Sequence[Genome],
    raw: np.ndarray,
    species: Sequence[Species],
    generation: int,
    config: NEATConfig,
    tracker: InnovationTracker,
    rng: np.random.Generator,
) -> tuple[list[Genome], list[tuple[int, ...]]]:
    """Breed the next generation (same size) from an evaluated one.

    Args:
        population: the evaluated generation.
        raw: (K,) its estimated fitness, NaN where a genome had no episode.
        species: its species; their improvement records are updated in place.
        generation: the evaluated generation's number (for the drop-off age).
        config: NEAT's settings.
        tracker: innovation numbers; a new generation of mutations is started.
        rng: all randomness.

    Returns:
        The children, and for each the indices of its parents in ``population``
        (one for an elite copy or a mutation-only child, two for crossover: the
        first parent drawn, then the second).
    """
    tracker.new_generation()
    shifted = shifted_fitness(raw, config)
    champion = int(np.argmax(shifted))
    ranked = []  # members of each species, best first
    shares = np.empty(len(species))
    for k, s in enumerate(species):
        members = np.asarray(s.members)
        order = members[np.argsort(-shifted[members], kind="stable")]
        ranked.append(order)
        evaluated = raw[members][~np.isnan(raw[members])]
        if evaluated.shape[0]:
            s.record(float(evaluated.max()), generation)
        # Explicit fitness sharing: the species' summed adjusted fitness, each member's
        # fitness divided by the species size, is its mean shifted fitness.
        shares[k] = shifted[members].mean()
        if s.stagnant(generation, config.dropoff_age) and champion not in s.members:
            shares[k] *= config.dropoff_penalty
    counts = offspring_counts(shares, len(population))
    n_genes = np.array([g.n_genes for g in population])

    children: list[Genome] = []
    parents: list[tuple[int, ...]] = []
    for k, order in enumerate(ranked):
        n_children = int(counts[k])
        if n_children == 0:
            continue
        if order.shape[0] > config.elitism_min_members:
            children.append(population[order[0]].clone_unchanged())
            parents.append((int(order[0]),))
            n_children -= 1
        pool = order[: min(order.shape[0], int(config.survival_threshold * order.shape[0]) + 1)]
        for _ in range(n_children):
            mom = int(pool[rng.integers(pool.shape[0])])
            if pool.shape[0] == 1 or rng.random() < config.mutate_only_prob:
                dad = mom
            elif len(ranked) > 1 and rng.random() < config.interspecies_mating_rate:
                other = int(rng.integers(len(ranked) - 1))
                dad = int(ranked[other + (other >= k)][0])  # another species' champion
            else:
                dad = int(pool[rng.integers(pool.shape[0])])
            if dad == mom:
                child = population[mom].copy()
                mutate(child, tracker, config, rng)
                parents.append((mom,))
            else:
                # Stanley's C++: on equal fitness the smaller genome counts as fitter.
                mom_first = (shifted[mom], -n_genes[mom]) >= (shifted[dad], -n_genes[dad])
                fitter, second = (mom, dad) if mom_first else (dad, mom)
                child = crossover(population[fitter], population[second], config, rng)
                if rng.random() >= config.mate_only_prob:
                    mutate(child, tracker, config, rng)
                parents.append((mom, dad))
            children.append(child)
    return children, parents
