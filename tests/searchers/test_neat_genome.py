"""NEAT genomes: innovation numbers, mutations, crossover, compilation to a Network."""

from __future__ import annotations

import numpy as np
import pytest

from evalloc.networks import SIGMOID_SLOPE
from evalloc.searchers.neat import NEAT, Genome, NEATConfig
from evalloc.searchers.neat.genome import (
    add_link,
    add_node,
    crossover,
    initial_genome,
    mutate_weights,
)
from evalloc.searchers.neat.innovation import InnovationTracker

CONFIG = NEATConfig()


def evaluate_directly(genome: Genome, x: np.ndarray) -> np.ndarray:
    """The genome's outputs by recursion over its enabled genes (no Network involved)."""
    bias = dict(zip(genome.node_id.tolist(), genome.bias.tolist(), strict=True))
    incoming: dict[int, list[tuple[int, float]]] = {}
    for s, t, w, on in zip(
        genome.source, genome.target, genome.weight, genome.enabled, strict=True
    ):
        if on:
            incoming.setdefault(int(t), []).append((int(s), float(w)))

    def value(node: int) -> float:
        if node < genome.n_inputs:
            return float(x[node])
        total = bias.get(node, 0.0) + sum(w * value(s) for s, w in incoming.get(node, []))
        return 1.0 / (1.0 + np.exp(-SIGMOID_SLOPE * total))

    outputs = range(genome.n_inputs, genome.n_inputs + genome.n_outputs)
    return np.array([value(o) for o in outputs])


def test_initial_genome_links_every_input_to_every_output() -> None:
    g = initial_genome(3, 2, CONFIG, np.random.default_rng(0))
    assert g.n_genes == 6 and g.n_hidden == 0 and g.enabled.all()
    assert set(zip(g.source.tolist(), g.target.tolist(), strict=True)) == {
        (i, o) for i in range(3) for o in (3, 4)
    }
    assert np.array_equal(g.innovation, np.arange(6))
    assert np.all(np.abs(g.weight) <= CONFIG.initial_weight_range)


def test_same_split_in_one_generation_gets_the_same_numbers() -> None:
    rng = np.random.default_rng(1)
    tracker = InnovationTracker(next_innovation=6, next_node_id=5)
    base = initial_genome(3, 2, CONFIG, rng)
    base.enabled[:] = False
    base.enabled[4] = True  # the only gene add_node can split: 2 -> 3
    first, second, later = base.copy(), base.copy(), base.copy()
    assert add_node(first, tracker, rng) and add_node(second, tracker, rng)
    assert np.array_equal(first.innovation, second.innovation)
    assert np.array_equal(first.node_id, second.node_id)
    assert first.innovation.tolist()[-2:] == [6, 7] and first.node_id.tolist() == [3, 4, 5]

    tracker.new_generation()  # the same split in a later generation is a new innovation
    assert add_node(later, tracker, rng)
    assert later.innovation.tolist()[-2:] == [8, 9] and later.node_id.tolist() == [3, 4, 6]


def test_same_new_link_in_one_generation_gets_the_same_innovation() -> None:
    tracker = InnovationTracker(next_innovation=10, next_node_id=5)
    assert tracker.link(0, 5) == tracker.link(0, 5) == 10
    assert tracker.link(5, 3) == 11
    tracker.new_generation()
    assert tracker.link(0, 5) == 12


def test_innovations_are_consistent_across_a_bred_population() -> None:
    """Within a generation, one innovation means one (source, target) and vice versa."""
    config = NEATConfig(add_node_prob=0.3, add_link_prob=0.5)
    neat = NEAT(3, 2, rng=np.random.default_rng(2), config=config, population=60)
    rng = np.random.default_rng(3)
    for _ in range(5):
        first_new = neat._tracker.next_innovation
        neat.tell(_estimates(rng.normal(size=60)))
    by_innovation: dict[int, tuple[int, int]] = {}
    for g in neat.ask():
        for k, s, t in zip(g.innovation, g.source, g.target, strict=True):
            assert by_innovation.setdefault(int(k), (int(s), int(t))) == (int(s), int(t))
    # The last generation's new genes: one innovation per (source, target) pair.
    pairs = [pair for k, pair in by_innovation.items() if k >= first_new]
    assert len(pairs) >= 4
    assert len(set(pairs)) == len(pairs)
    # New genes cannot be inherited within their generation, so a new innovation in
    # two genomes is the same mutation made twice and numbered once.
    shared = [k for k in set(by_innovation) if k >= first_new]
    holders = [sum(int(k in g.innovation) for g in neat.ask()) for k in shared]
    assert max(holders) >= 2


def test_add_link_never_closes_a_cycle() -> None:
    config = NEATConfig(add_node_prob=0.5, add_link_prob=1.0)
    rng = np.random.default_rng(4)
    tracker = InnovationTracker(next_innovation=4, next_node_id=4)
    g = initial_genome(2, 2, config, rng)
    for _ in range(60):
        if rng.random() < 0.4:
            add_node(g, tracker, rng)
        else:
            add_link(g, tracker, config, rng)
        every_gene_on = g.copy()
        every_gene_on.enabled[:] = True
        every_gene_on.network()  # from_edges rejects a cycle
    assert g.n_hidden >= 5
    pairs = list(zip(g.source.tolist(), g.target.tolist(), strict=True))
    assert len(set(pairs)) == len(pairs)
    assert np.all(np.diff(g.innovation) > 0)


def test_add_link_reports_when_nothing_is_left_to_connect() -> None:
    g = initial_genome(2, 1, CONFIG, np.random.default_rng(0))
    assert not add_link(g, InnovationTracker(2, 3), CONFIG, np.random.default_rng(0))
    assert g.n_genes == 2


def test_weight_mutation_perturbs_by_at_most_the_power_or_replaces() -> None:
    config = NEATConfig.mountain_car()
    g = initial_genome(20, 3, config, np.random.default_rng(5))
    before = g.weight.copy()
    mutate_weights(g, config, np.random.default_rng(6))
    step = np.abs(g.weight - before)
    perturbed = step <= config.weight_mutation_power
    assert np.all(step > 0)
    assert 0.8 < perturbed.mean() < 1.0  # about 90% perturbed, the rest replaced


def _pair() -> tuple[Genome, Genome]:
    """Two genomes over inputs 0, 1, output 2, hidden 3 and 4.

    fitter: innovations 0 1 2 3 5 8; other: 0 1 2 4 6. Matching 0 1 2; disjoint 3, 5
    (fitter) and 4, 6 (other); excess 8 (fitter).
    """
    fitter = Genome.from_genes(
        2,
        1,
        [
            (0, 0, 2, 0.5, True),
            (1, 1, 2, -0.5, True),
            (2, 0, 3, 1.0, False),
            (3, 3, 2, 0.0, True),
            (5, 1, 3, 0.2, True),
            (8, 0, 4, 0.3, True),
        ],
        bias={2: 0.1, 3: 0.2, 4: 0.3},
    )
    other = Genome.from_genes(
        2,
        1,
        [
            (0, 0, 2, 0.5, True),
            (1, 1, 2, 0.5, True),
            (2, 0, 3, 0.0, True),
            (4, 1, 4, 0.1, True),
            (6, 4, 2, 0.1, True),
        ],
        bias={2: -0.1, 3: -0.2, 4: -0.3},
    )
    return fitter, other


def test_crossover_takes_structure_from_the_fitter_and_matching_genes_from_either() -> None:
    fitter, other = _pair()
    rng = np.random.default_rng(7)
    children = [crossover(fitter, other, CONFIG, rng) for _ in range(400)]
    for child in children:
        # Disjoint and excess genes come from the fitter parent only.
        assert child.innovation.tolist() == [0, 1, 2, 3, 5, 8]
        assert child.weight[3:].tolist() == [0.0, 0.2, 0.3]
        assert child.node_id.tolist() == fitter.node_id.tolist()
    matching_weight = np.array([c.weight[1] for c in children])
    assert set(matching_weight.tolist()) == {-0.5, 0.5}  # gene 1 from either parent
    assert 0.4 < (matching_weight == 0.5).mean() < 0.6
    output_bias = np.array([c.bias[0] for c in children])
    assert set(output_bias.tolist()) == {0.1, -0.1}
    # Gene 2 is disabled in one parent: disabled in ~75% of children; gene 0 never.
    assert 0.7 < np.mean([not c.enabled[2] for c in children]) < 0.8
    assert all(c.enabled[0] and c.enabled[3] for c in children)
    # Parents unchanged.
    assert fitter.weight.tolist() == [0.5, -0.5, 1.0, 0.0, 0.2, 0.3]


def test_compiled_genome_equals_direct_evaluation_by_hand() -> None:
    """Hidden nodes, a disabled gene, a hidden node without inputs, one without outputs."""
    g = Genome.from_genes(
        3,
        2,
        [
            (0, 0, 3, 0.7, True),
            (1, 1, 3, -1.2, False),  # split by node 5
            (2, 2, 4, 0.4, True),
            (3, 1, 5, 1.0, True),
            (4, 5, 3, -1.2, True),
            (5, 5, 6, 0.9, True),  # node 6 leads nowhere
            (6, 0, 7, 0.5, False),  # node 7 has no enabled input
            (7, 7, 4, 2.0, True),
            (8, 6, 4, 0.0, False),
        ],
        bias={3: 0.1, 4: -0.3, 5: 0.25, 6: 1.0, 7: -0.5},
    )
    net = g.network()
    assert net.n_inputs == 3 and net.n_outputs == 2
    for x in np.random.default_rng(8).uniform(-1, 1, (20, 3)):
        np.testing.assert_allclose(net.forward(x), evaluate_directly(g, x), rtol=1e-12)
    assert g.network() is net  # compiled once


def test_evolved_genomes_compile_to_their_direct_evaluation() -> None:
    config = NEATConfig(add_node_prob=0.3, add_link_prob=0.4)
    neat = NEAT(4, 3, rng=np.random.default_rng(9), config=config, population=40)
    rng = np.random.default_rng(10)
    for _ in range(8):
        neat.tell(_estimates(rng.normal(size=40)))
    genomes = neat.ask()
    assert any(g.n_hidden >= 2 for g in genomes)
    assert any(not g.enabled.all() for g in genomes)
    xs = rng.uniform(-1, 1, (5, 4))
    for g in genomes:
        net = neat.policy(g)
        for x in xs:
            np.testing.assert_allclose(net.forward(x), evaluate_directly(g, x), rtol=1e-12)


@pytest.mark.parametrize(
    ("genes", "message"),
    [
        ([], "at least one"),
        ([(0, 0, 2, 1.0, True), (0, 1, 2, 1.0, True)], "once"),
        ([(0, 2, 0, 1.0, True)], "enter an input"),
        ([(0, 0, 3, 1.0, True), (1, 3, 4, 1.0, True), (2, 4, 3, 1.0, False)], "cycle"),
    ],
)
def test_hand_written_genomes_are_checked(genes: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Genome.from_genes(2, 1, genes)


def _estimates(mean: np.ndarray):  # type: ignore[no-untyped-def]
    from evalloc.allocators import Estimates

    n = mean.shape[0]
    nan = np.full(n, np.nan)
    return Estimates(mean=mean, count=np.ones(n, dtype=np.int64), std=nan, sem=nan)
