"""NEAT reproduction: shifted fitness, sharing, elitism, survival, drop-off, mating."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from evalloc.searchers.neat import NEATConfig
from evalloc.searchers.neat.genome import Genome, initial_genome
from evalloc.searchers.neat.innovation import InnovationTracker
from evalloc.searchers.neat.reproduction import offspring_counts, reproduce, shifted_fitness
from evalloc.searchers.neat.species import Species

CONFIG = NEATConfig()


def _population(n: int, seed: int = 0) -> list[Genome]:
    rng = np.random.default_rng(seed)
    return [initial_genome(3, 2, CONFIG, rng) for _ in range(n)]


def _species(sizes: list[int]) -> list[Species]:
    out, start = [], 0
    for key, size in enumerate(sizes):
        members = list(range(start, start + size))
        out.append(Species(key, representative=None, members=members))  # type: ignore[arg-type]
        start += size
    return out


def _breed(population, raw, species, config=CONFIG, generation=0, seed=1):  # type: ignore[no-untyped-def]
    tracker = InnovationTracker(6, 5)
    return reproduce(
        population, raw, species, generation, config, tracker, np.random.default_rng(seed)
    )


def _species_of(parents: list[tuple[int, ...]], species: list[Species]) -> np.ndarray:
    """Children per species, by the species of each child's first parent."""
    where = {i: k for k, s in enumerate(species) for i in s.members}
    return np.bincount([where[p[0]] for p in parents], minlength=len(species))


def test_shifted_fitness_is_positive_and_puts_unevaluated_genomes_last() -> None:
    raw = np.array([-2500.0, np.nan, -100.0, -1300.0, np.nan])
    shifted = shifted_fitness(raw, CONFIG)
    eps = CONFIG.fitness_shift * 2400.0
    np.testing.assert_allclose(shifted, [eps, 0.0, 2400.0 + eps, 1200.0 + eps, 0.0])
    np.testing.assert_allclose(shifted_fitness(np.full(3, -7.0), CONFIG), 1.0)
    np.testing.assert_allclose(shifted_fitness(np.full(3, np.nan), CONFIG), 1.0)
    # Scale free: returns a hundred times larger shift to a hundred times larger values.
    np.testing.assert_allclose(shifted_fitness(raw * 100, CONFIG), shifted * 100)


@given(
    st.lists(st.floats(0.0, 1e6), min_size=1, max_size=30).filter(lambda s: sum(s) > 0),
    st.integers(1, 500),
)
def test_offspring_counts_sum_to_the_population_and_follow_the_shares(
    shares: list[float], total: int
) -> None:
    counts = offspring_counts(np.array(shares), total)
    assert counts.sum() == total and counts.min() >= 0
    quotas = np.array(shares) / sum(shares) * total
    assert np.all(np.abs(counts - quotas) < 1.0 + 1e-9)


def test_offspring_follow_the_mean_fitness_of_each_species() -> None:
    # Species A: 10 genomes of fitness 3; B: 30 of fitness 1 (shifted: 3 -> 2 + eps).
    population = _population(40)
    raw = np.array([3.0] * 10 + [1.0] * 30)
    species = _species([10, 30])
    children, parents = _breed(population, raw, species)
    assert len(children) == 40
    eps = CONFIG.fitness_shift * 2.0
    expected = offspring_counts(np.array([2.0 + eps, eps]), 40)  # shares: mean shifted fitness
    assert _species_of(parents, species).tolist() == expected.tolist() == [40, 0]


def test_champion_of_each_species_larger_than_five_is_copied_unchanged() -> None:
    population = _population(18)
    networks = [g.network() for g in population]  # compiled, as the loop does before tell
    raw = np.random.default_rng(2).normal(size=18)
    species = _species([6, 7, 5])
    children, parents = _breed(population, raw, species)
    assert len(children) == 18
    for s in species:
        champion = max(s.members, key=lambda i: raw[i])
        copies = [c for c, p in zip(children, parents, strict=True) if p == (champion,)]
        elites = [c for c in copies if c.weight is population[champion].weight]
        if len(s.members) > CONFIG.elitism_min_members:
            assert len(elites) == 1
            assert elites[0].network() is networks[champion]  # not compiled again
        else:
            assert elites == []  # species of five: no elite


def test_only_the_top_of_each_species_reproduces() -> None:
    population = _population(20)
    raw = np.arange(20, dtype=float)[::-1]  # genome 0 best
    species = _species([20])
    _, parents = _breed(population, raw, species)
    allowed = set(range(int(0.2 * 20) + 1))  # Stanley: floor(0.2 * size) + 1 parents
    assert {i for p in parents for i in p} <= allowed
    assert len({i for p in parents for i in p}) == len(allowed)


def test_unevaluated_genomes_rank_below_every_evaluated_one() -> None:
    population = _population(20)
    raw = np.full(20, np.nan)  # even genomes had no episode
    raw[1::2] = -1e6 - np.arange(10)  # evaluated, all very bad; genome 1 the best
    _, parents = _breed(population, raw, _species([20]))
    # floor(0.2 * 20) + 1 = 5 survivors, all of them evaluated: 1, 3, 5, 7, 9.
    assert {i for p in parents for i in p} == {1, 3, 5, 7, 9}


def test_stagnant_species_are_penalized_unless_they_hold_the_champion() -> None:
    population = _population(40)
    raw = np.concatenate([np.linspace(0, 1, 20), np.linspace(0, 1, 20)])
    config = NEATConfig(dropoff_age=10)

    def children_per_species(stagnant_key: int, champion_at: int) -> list[int]:
        species = _species([20, 20])
        for s in species:
            s.best_fitness, s.last_improved = 5.0, 0  # no improvement since generation 0
        species[1 - stagnant_key].last_improved = 15
        values = raw.copy()
        values[champion_at] = 1.5
        _, parents = _breed(population, values, species, config=config, generation=20)
        return _species_of(parents, species).tolist()

    # Species 0 stagnant for 20 >= 10 generations: its share drops by a factor 100.
    assert children_per_species(stagnant_key=0, champion_at=39) == [0, 40]
    # The same species holding the population champion is spared.
    fair = children_per_species(stagnant_key=0, champion_at=19)
    assert 18 <= fair[0] <= 22
    # Not yet stagnant (9 < 10 generations): no penalty.
    species = _species([20, 20])
    for s in species:
        s.best_fitness, s.last_improved = 5.0, 11
    _, parents = _breed(population, raw, species, config=config, generation=20)
    assert _species_of(parents, species).tolist() == [20, 20]


def test_species_stagnation_counts_generations_since_improvement() -> None:
    s = Species(0, representative=None, members=[0])  # type: ignore[arg-type]
    s.record(-50.0, generation=3)
    s.record(-60.0, generation=4)  # worse: no improvement
    assert s.last_improved == 3 and s.best_fitness == -50.0
    assert not s.stagnant(102, dropoff_age=100) and s.stagnant(103, dropoff_age=100)


def test_interspecies_mating_takes_the_other_species_champion() -> None:
    population = _population(24)
    raw = np.random.default_rng(3).normal(size=24)
    species = _species([12, 12])
    config = NEATConfig(interspecies_mating_rate=1.0, mutate_only_prob=0.0)
    _, parents = _breed(population, raw, species, config=config)
    champions = {max(s.members, key=lambda i: raw[i]) for s in species}
    crosses = [p for p in parents if len(p) == 2]
    assert len(crosses) >= 15
    for mom, dad in crosses:
        assert dad in champions and (mom < 12) != (dad < 12)


def test_without_mating_every_child_has_one_parent() -> None:
    population = _population(20)
    raw = np.random.default_rng(4).normal(size=20)
    config = NEATConfig(mutate_only_prob=1.0)
    _, parents = _breed(population, raw, _species([20]), config=config)
    assert all(len(p) == 1 for p in parents)


@pytest.mark.parametrize("seed", [5, 6])
def test_reproduction_is_reproducible_from_the_seed(seed: int) -> None:
    population = _population(30)
    raw = np.random.default_rng(7).normal(size=30)
    a = _breed(population, raw, _species([15, 15]), seed=seed)
    b = _breed(population, raw, _species([15, 15]), seed=seed)
    assert a[1] == b[1]
    for x, y in zip(a[0], b[0], strict=True):
        assert np.array_equal(x.innovation, y.innovation) and np.array_equal(x.weight, y.weight)
