"""Speciation: niches by compatibility distance, with a threshold that finds the target.

Genomes are placed one at a time: a genome joins the first species whose
representative, a randomly chosen member of that species in the previous generation,
is closer than the compatibility threshold ``delta_t``; a genome that fits no species
founds a new one and represents it for the rest of the pass (Whiteson and Stone 2006,
section 2.3). Species left without members die out.

The paper asks for 6 species (Appendix A) rather than a fixed threshold: after every
generation ``delta_t`` moves by a step toward that number, lower when there are too
few species and higher when there are too many, never below a floor (as in Stanley's
rtNEAT and later NEAT releases; neat-python keeps ``delta_t`` fixed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from evalloc.searchers.neat.config import NEATConfig
from evalloc.searchers.neat.distance import compatibility_distance, distance_matrix
from evalloc.searchers.neat.genome import Genome


@dataclass
class Species:
    """One niche of the current generation.

    ``members`` index the current population. ``best_fitness`` and ``last_improved``
    (a generation number) track improvement for the drop-off age.
    """

    key: int
    representative: Genome
    members: list[int] = field(default_factory=list)
    created: int = 0
    best_fitness: float = -math.inf
    last_improved: int = 0

    def record(self, fitness: float, generation: int) -> None:
        """Note this generation's best raw fitness of the species (NaN: none evaluated)."""
        if fitness > self.best_fitness:
            self.best_fitness = fitness
            self.last_improved = generation

    def stagnant(self, generation: int, dropoff_age: int) -> bool:
        """True once ``dropoff_age`` generations have passed without improvement."""
        return generation - self.last_improved >= dropoff_age


def adjust_threshold(threshold: float, n_species: int, config: NEATConfig) -> float:
    """Move the compatibility threshold one step toward ``config.target_species``.

    Args:
        threshold: the current ``delta_t``.
        n_species: how many species the current generation has.
        config: supplies the target, the step and the floor.

    Returns:
        The threshold for the next speciation.
    """
    if n_species < config.target_species:
        threshold -= config.threshold_step  # fewer, larger species: split them
    elif n_species > config.target_species:
        threshold += config.threshold_step
    return max(threshold, config.threshold_floor)


def choose_representatives(
    species: Sequence[Species], population: Sequence[Genome], rng: np.random.Generator
) -> None:
    """Give every species a randomly chosen member as its representative, in place."""
    for s in species:
        s.representative = population[s.members[int(rng.integers(len(s.members)))]]


def speciate(
    population: Sequence[Genome],
    previous: Sequence[Species],
    threshold: float,
    config: NEATConfig,
    generation: int,
    next_key: int,
) -> list[Species]:
    """Divide a new generation into species.

    Args:
        population: the new generation, in order.
        previous: the previous generation's species, each with its representative.
        threshold: the compatibility threshold ``delta_t``.
        config: supplies the coefficients of Eq. (1).
        generation: the new generation's number (the creation time of new species).
        next_key: the first unused species key.

    Returns:
        The species with at least one member: surviving ones first, in their old order,
        then new ones in order of foundation.
    """
    carried = [
        Species(s.key, s.representative, [], s.created, s.best_fitness, s.last_improved)
        for s in previous
    ]
    founded: list[Species] = []
    if carried:
        fits = distance_matrix(population, [s.representative for s in carried], config) < threshold
        first_fit = np.where(fits.any(axis=1), fits.argmax(axis=1), -1).tolist()
    else:
        first_fit = [-1] * len(population)
    for i, genome in enumerate(population):
        k = first_fit[i]
        if k >= 0:
            carried[k].members.append(i)
            continue
        for s in founded:
            if compatibility_distance(genome, s.representative, config) < threshold:
                s.members.append(i)
                break
        else:
            founded.append(
                Species(next_key + len(founded), genome, [i], generation, -math.inf, generation)
            )
    return [s for s in carried if s.members] + founded
