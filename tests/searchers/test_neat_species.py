"""NEAT's compatibility distance (Eq. 1), speciation and the adaptive threshold."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from evalloc.allocators import Estimates
from evalloc.searchers.neat import NEAT, Genome, NEATConfig
from evalloc.searchers.neat.distance import compatibility_distance, distance_matrix
from evalloc.searchers.neat.genome import initial_genome
from evalloc.searchers.neat.species import Species, adjust_threshold, speciate

CONFIG = NEATConfig()


def _genome(genes: list[tuple[int, float]]) -> Genome:
    """Genes (innovation, weight) as links from input 0 to distinct hidden nodes -> output 1."""
    rows = [(k, 0, 10 + k, w, True) for k, w in genes]
    return Genome.from_genes(1, 1, rows)


def test_distance_matches_a_hand_computation() -> None:
    a = _genome([(1, 0.5), (2, -0.5), (3, 1.0), (4, 0.0), (5, 0.2), (8, 0.3)])
    b = _genome([(1, 0.5), (2, 0.5), (3, 0.0), (6, 0.1), (7, 0.1)])
    # Matching 1, 2, 3: |0| + |1| + |1| -> W = 2/3. Excess: 8 (beyond b's last, 7): E = 1.
    # Disjoint: 4, 5 (a) and 6, 7 (b): D = 4. N = 6 (the larger genome).
    # delta = 1 * 1/6 + 1 * 4/6 + 2 * 2/3 = 13/6.
    assert compatibility_distance(a, b, CONFIG) == pytest.approx(13 / 6)
    assert compatibility_distance(b, a, CONFIG) == pytest.approx(13 / 6)
    custom = NEATConfig(excess_coefficient=3.0, disjoint_coefficient=0.5, weight_coefficient=1.0)
    assert compatibility_distance(a, b, custom) == pytest.approx(3 / 6 + 2 / 6 + 2 / 3)


def test_distance_without_matching_genes_has_no_weight_term() -> None:
    a = _genome([(1, 0.5), (2, 0.5)])
    b = _genome([(3, -9.0)])
    # a's genes are disjoint (within b's range), b's is excess: E = 1, D = 2, N = 2.
    assert compatibility_distance(a, b, CONFIG) == pytest.approx(1 / 2 + 2 / 2)


def test_distance_matrix_equals_the_pairwise_distance() -> None:
    config = NEATConfig(add_node_prob=0.3, add_link_prob=0.4)
    neat = NEAT(3, 2, rng=np.random.default_rng(0), config=config, population=30)
    rng = np.random.default_rng(1)
    for _ in range(6):
        neat.tell(_estimates(rng.normal(size=30)))
    genomes = neat.ask()
    full = neat.distance_matrix()
    expected = np.array([[compatibility_distance(a, b, config) for b in genomes] for a in genomes])
    np.testing.assert_allclose(full, expected, atol=1e-12)
    np.testing.assert_allclose(full, full.T, atol=1e-12)
    assert np.all(np.diag(full) == 0) and full.max() > 0
    assert neat.distance(3, 7) == pytest.approx(full[3, 7])
    block = distance_matrix(genomes[:4], genomes[10:13], config)
    np.testing.assert_allclose(block, expected[:4, 10:13], atol=1e-12)


@pytest.mark.parametrize(
    ("threshold", "n_species", "expected"),
    [(3.0, 1, 2.7), (3.0, 5, 2.7), (3.0, 6, 3.0), (3.0, 7, 3.3), (3.0, 40, 3.3), (0.4, 2, 0.3)],
)
def test_threshold_moves_one_step_toward_the_target(
    threshold: float, n_species: int, expected: float
) -> None:
    assert adjust_threshold(threshold, n_species, CONFIG) == pytest.approx(expected)


def test_threshold_tracks_the_target_species_count_during_a_run() -> None:
    neat = NEAT(4, 2, rng=np.random.default_rng(2), config=NEATConfig(), population=100)
    rng = np.random.default_rng(3)
    history = [neat.info()]
    for _ in range(30):
        neat.tell(_estimates(rng.normal(size=100)))
        history.append(neat.info())
    assert history[0] == {"n_species": 1.0, "threshold": 3.0}
    for before, after in itertools.pairwise(history):
        step = after["threshold"] - before["threshold"]
        if before["n_species"] < 6:
            assert step == pytest.approx(-0.3) or after["threshold"] == pytest.approx(0.3)
        elif before["n_species"] > 6:
            assert step == pytest.approx(0.3)
        else:
            assert step == 0
    assert max(h["n_species"] for h in history[10:]) >= 4
    assert 3 <= np.mean([h["n_species"] for h in history[-10:]]) <= 12


def test_speciation_places_each_genome_in_the_first_compatible_species() -> None:
    rng = np.random.default_rng(4)
    near = initial_genome(2, 1, CONFIG, rng)
    far = near.copy()
    far.weight += 5.0  # distance 2 * 5 = 10 from `near`
    population = [near.copy(), far.copy(), near.copy(), far.copy(), far.copy()]
    population[2].weight += 0.1  # distance 0.2 from `near`
    old = [Species(key=7, representative=near, members=[0], created=0)]
    species = speciate(population, old, threshold=1.0, config=CONFIG, generation=3, next_key=8)
    assert [(s.key, s.members) for s in species] == [(7, [0, 2]), (8, [1, 3, 4])]
    assert species[1].created == 3 and species[1].representative is population[1]
    # Every genome in exactly one species.
    assert sorted(i for s in species for i in s.members) == list(range(5))


def test_species_without_members_die_out() -> None:
    rng = np.random.default_rng(5)
    g = initial_genome(2, 1, CONFIG, rng)
    stranger = g.copy()
    stranger.weight += 50.0
    old = [Species(0, stranger, [0]), Species(1, g, [1])]
    species = speciate([g.copy(), g.copy()], old, 1.0, CONFIG, generation=1, next_key=2)
    assert [s.key for s in species] == [1]


def _estimates(mean: np.ndarray) -> Estimates:
    n = mean.shape[0]
    nan = np.full(n, np.nan)
    return Estimates(mean=mean, count=np.ones(n, dtype=np.int64), std=nan, sem=nan)
