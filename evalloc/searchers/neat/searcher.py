"""NEAT as an ask/tell searcher (Stanley and Miikkulainen 2002; Whiteson and Stone 2006).

The generation cycle: :meth:`NEAT.ask` hands out the genomes; :meth:`NEAT.tell` takes
the allocator's estimates, moves the compatibility threshold toward the target number
of species, breeds the next generation (:mod:`.reproduction`) and divides it into
species (:mod:`.species`); :meth:`NEAT.policy` compiles a genome to a
:class:`~evalloc.networks.Network` for the domain kernels.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from evalloc.networks import Network
from evalloc.searchers.base import Searcher
from evalloc.searchers.neat.config import NEATConfig
from evalloc.searchers.neat.distance import compatibility_distance, distance_matrix
from evalloc.searchers.neat.genome import Genome, initial_genome
from evalloc.searchers.neat.innovation import InnovationTracker
from evalloc.searchers.neat.reproduction import reproduce
from evalloc.searchers.neat.species import (
    Species,
    adjust_threshold,
    choose_representatives,
    speciate,
)


class NEAT(Searcher):
    """NeuroEvolution of Augmenting Topologies, driven by ask/tell.

    Args:
        n_inputs: network inputs (the domain's ``n_inputs``), at least 1.
        n_outputs: network outputs, one per action, at least 1.
        rng: the generator behind every random choice (keyword only).
        config: the settings; default ``NEATConfig()``. Use
            ``NEATConfig.mountain_car()`` or ``NEATConfig.scheduling()`` for the paper's.
        population: genomes per generation (the paper: 100), at least 1.

    Example::

        neat = NEAT(domain.n_inputs, domain.n_outputs, rng=np.random.default_rng(0),
                    config=NEATConfig.mountain_car())
        genomes = neat.ask()
        ...  # evaluate neat.policy(g) for g in genomes with an allocator
        neat.tell(allocator.estimates())
    """

    def __init__(
        self,
        n_inputs: int,
        n_outputs: int,
        *,
        rng: np.random.Generator,
        config: NEATConfig | None = None,
        population: int = 100,
    ) -> None:
        for name, value in (("n_inputs", n_inputs), ("n_outputs", n_outputs)):
            if not _is_int(value) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not _is_int(population) or population < 1:
            raise ValueError(
                f"population must be a positive integer (genomes per generation), "
                f"got {population!r}"
            )
        if not isinstance(rng, np.random.Generator):
            raise ValueError(
                f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), "
                f"got {type(rng).__name__}"
            )
        config = NEATConfig() if config is None else config
        if not isinstance(config, NEATConfig):
            raise ValueError(f"config must be a NEATConfig, got {type(config).__name__}")
        self.n_inputs, self.n_outputs = int(n_inputs), int(n_outputs)
        self.config = config
        self.population_size = int(population)
        self.rng = rng
        self.generation = 0
        self.threshold = config.compatibility_threshold
        self._tracker = InnovationTracker(
            next_innovation=self.n_inputs * self.n_outputs,
            next_node_id=self.n_inputs + self.n_outputs,
        )
        self._population = [
            initial_genome(self.n_inputs, self.n_outputs, config, rng)
            for _ in range(self.population_size)
        ]
        self._parents: list[tuple[int, ...]] = [() for _ in self._population]
        self._species: list[Species] = speciate(
            self._population, [], self.threshold, config, self.generation, next_key=0
        )
        self._next_species_key = len(self._species)
        self._champion: Genome | None = None
        self._distances: np.ndarray | None = None

    def ask(self) -> list[Genome]:
        """This generation's genomes (the same list until :meth:`tell`)."""
        return self._population

    def tell(self, estimates: Any) -> None:
        """Breed the next generation from the estimates of the genomes from :meth:`ask`.

        Args:
            estimates: has ``mean`` (K,) and ``count`` (K,) in the order of
                :meth:`ask` (an ``evalloc.allocators.Estimates``). Fitness is the mean;
                genomes with count 0 rank below every evaluated genome.

        Raises:
            ValueError: if the arrays do not have one entry per genome, or an evaluated
                genome's mean is not finite.
        """
        mean = np.asarray(estimates.mean, dtype=np.float64)
        count = np.asarray(estimates.count)
        k = self.population_size
        if mean.shape != (k,) or count.shape != (k,):
            raise ValueError(
                f"estimates must have one mean and one count per genome ({k},); "
                f"got mean {mean.shape} and count {count.shape}"
            )
        evaluated = count > 0
        if not np.isfinite(mean[evaluated]).all():
            bad = int(np.flatnonzero(evaluated & ~np.isfinite(mean))[0])
            raise ValueError(f"genome {bad} has {count[bad]} episodes but mean {mean[bad]}")
        raw = np.where(evaluated, mean, np.nan)
        if evaluated.any():
            self._champion = self._population[int(np.nanargmax(raw))]

        # Stanley's order: the threshold follows this generation's species count and
        # is used to speciate the offspring.
        self.threshold = adjust_threshold(self.threshold, len(self._species), self.config)
        choose_representatives(self._species, self._population, self.rng)
        children, parents = reproduce(
            self._population,
            raw,
            self._species,
            self.generation,
            self.config,
            self._tracker,
            self.rng,
        )
        self.generation += 1
        self._species = speciate(
            children,
            self._species,
            self.threshold,
            self.config,
            self.generation,
            self._next_species_key,
        )
        self._next_species_key = max(s.key for s in self._species) + 1
        self._population, self._parents = children, parents
        self._distances = None

    def policy(self, candidate: Genome) -> Network:
        """The compiled network of a genome (compiled once, then cached on it).

        Raises:
            ValueError: if ``candidate`` is not a genome of this searcher's sizes.
        """
        if not isinstance(candidate, Genome):
            raise ValueError(f"policy expects a NEAT Genome, got {type(candidate).__name__}")
        if candidate.n_inputs != self.n_inputs or candidate.n_outputs != self.n_outputs:
            raise ValueError(
                f"this NEAT builds networks with {self.n_inputs} inputs and "
                f"{self.n_outputs} outputs; the genome has {candidate.n_inputs} and "
                f"{candidate.n_outputs}"
            )
        return candidate.network()

    def info(self) -> dict[str, float]:
        """``n_species`` of the current generation and the ``threshold`` that divided it."""
        return {"n_species": float(len(self._species)), "threshold": float(self.threshold)}

    def champion(self) -> Genome:
        """The genome with the best estimate in the last generation told.

        Raises:
            RuntimeError: before any evaluated generation was told.
        """
        if self._champion is None:
            raise RuntimeError("no champion yet: tell() the estimates of a generation first")
        return self._champion

    @property
    def species(self) -> list[Species]:
        """The current generation's species (``members`` index :meth:`ask`'s list)."""
        return self._species

    def parents(self, candidate_index: int) -> tuple[int, ...]:
        """Indices, in the previous generation's :meth:`ask` list, of a genome's parents.

        Empty for the initial population; one index for an elite copy or a child of
        mutation alone; two (first parent, second parent) for a crossover child.
        """
        return self._parents[candidate_index]

    def distance(self, i: int, j: int) -> float:
        """Compatibility distance, Eq. (1), between genomes ``i`` and ``j`` of :meth:`ask`."""
        return compatibility_distance(self._population[i], self._population[j], self.config)

    def distance_matrix(self) -> np.ndarray:
        """(K, K) compatibility distances among the current genomes (computed once)."""
        if self._distances is None:
            self._distances = distance_matrix(self._population, None, self.config)
            self._distances.setflags(write=False)
        return self._distances


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)
