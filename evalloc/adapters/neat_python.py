"""neat-python 2.0: an ``eval_genomes`` callback that allocates episodes on-line.

neat-python owns its loop (``Population.run(eval_genomes, n)``) and asks only for a
callback that writes ``genome.fitness``. :func:`make_eval_genomes` builds one that
compiles every genome of the generation into a :class:`~evalloc.networks.Network`,
lets an allocator spend the generation's episodes over them (Whiteson and Stone 2006,
section 3) in the domain's compiled kernels, and writes each genome's average return,
with unevaluated genomes ranked below every evaluated one.

Translation (read from neat-python 2.0.0's ``nn.FeedForwardNetwork`` and
``activations``): a node computes ``act(bias + response * agg(w_i x_i))``; input pins
have keys ``-1, -2, ...`` and outputs ``0 .. n_out - 1``. With ``sum`` aggregation
this is ``act(bias + sum((response * w_i) x_i))``. neat-python steepens its sigmoid to
``1 / (1 + exp(-5 z))`` and its tanh to ``tanh(2.5 z)``, so the slope is folded into
the weights and bias of the node: ``k * z`` with ``k = 5 / 4.9`` for
:data:`~evalloc.networks.SIGMOID` (slope 4.9) and ``k = 2.5`` for tanh. neat-python
clamps ``5 z`` to [-60, 60] before its sigmoid; the compiled network does not, which
changes outputs by less than 1e-26. Other activations and aggregations have no
compiled counterpart and raise ``ValueError``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from evalloc.adapters.generation import run_generation
from evalloc.allocators.base import Estimates, EvaluationAllocator
from evalloc.core import checks
from evalloc.networks import IDENTITY, RELU, SIGMOID, SIGMOID_SLOPE, TANH, Network
from evalloc.runtime.budget import AdaptiveBudget
from evalloc.searchers.base import ranked_fitness

# neat-python activation name -> (Network activation code, slope folded into the inputs)
NEAT_ACTIVATIONS: dict[str, tuple[int, float]] = {
    "sigmoid": (SIGMOID, 5.0 / SIGMOID_SLOPE),
    "tanh": (TANH, 2.5),
    "relu": (RELU, 1.0),
    "identity": (IDENTITY, 1.0),
}


def genome_to_network(genome: Any, config: Any) -> Network:
    """Compile a neat-python ``DefaultGenome`` into a :class:`Network`.

    Args:
        genome: a feed-forward neat-python genome.
        config: its ``neat.Config``.

    Returns:
        A network whose outputs equal ``neat.nn.FeedForwardNetwork.create(genome,
        config).activate(x)`` (see the module docstring for the one rounding caveat).

    Raises:
        ValueError: for an activation or aggregation the compiled network cannot
            compute, or a recurrent genome.
    """
    gc = config.genome_config
    n_in = len(gc.input_keys)

    def node_id(key: int) -> int:
        return -key - 1 if key < 0 else n_in + key

    slope: dict[int, float] = {}
    bias: dict[int, float] = {}
    activation: dict[int, int] = {}
    for key, node in genome.nodes.items():
        if node.aggregation != "sum":
            raise ValueError(
                f"genome {genome.key} node {key} uses aggregation {node.aggregation!r}; "
                "the compiled network supports only 'sum' (set aggregation_default = sum "
                "and aggregation_options = sum)"
            )
        if node.activation not in NEAT_ACTIVATIONS:
            raise ValueError(
                f"genome {genome.key} node {key} uses activation {node.activation!r}; "
                f"the compiled network supports {sorted(NEAT_ACTIVATIONS)}"
            )
        code, k = NEAT_ACTIVATIONS[node.activation]
        nid = node_id(key)
        activation[nid] = code
        bias[nid] = k * node.bias
        slope[nid] = k * node.response
    edges = [
        (node_id(i), node_id(o), slope[node_id(o)] * cg.weight)
        for (i, o), cg in genome.connections.items()
        if cg.enabled
    ]
    outputs = [node_id(k) for k in gc.output_keys]
    return Network.from_edges(n_in, outputs, edges, bias=bias, activation=activation)


class GenomeEvaluator:
    """neat-python's ``eval_genomes(genomes, config)``, with on-line allocation.

    Build it with :func:`make_eval_genomes`. Every call is one generation.

    Attributes:
        history: per generation, the (budget,) returns in episode order (the on-line
            record).
        estimates: per generation, the allocator's estimates, in genome order.
    """

    def __init__(
        self,
        domain: Any,
        allocator: EvaluationAllocator,
        episodes_per_generation: int | AdaptiveBudget,
        rng: np.random.Generator,
    ) -> None:
        if not isinstance(episodes_per_generation, AdaptiveBudget):
            episodes_per_generation = int(
                checks.integer(episodes_per_generation, "episodes_per_generation", low=1)
            )
        checks.generator(rng)
        self.domain = domain
        self.allocator = allocator
        self.episodes_per_generation = episodes_per_generation
        # Separate streams, so allocators run with the same rng meet the same episodes.
        self.allocator_rng, self.episode_rng = rng.spawn(2)
        self.history: list[np.ndarray] = []
        self.estimates: list[Estimates] = []

    def __call__(self, genomes: list[tuple[int, Any]], config: Any) -> None:
        """Evaluate one generation and write ``genome.fitness`` for every genome."""
        gc = config.genome_config
        if (gc.num_inputs, gc.num_outputs) != (self.domain.n_inputs, self.domain.n_outputs):
            raise ValueError(
                f"the neat-python config has num_inputs = {gc.num_inputs} and num_outputs = "
                f"{gc.num_outputs}, but {getattr(self.domain, 'name', 'the domain')} needs "
                f"{self.domain.n_inputs} and {self.domain.n_outputs}"
            )
        networks = [genome_to_network(genome, config) for _, genome in genomes]
        e = self.episodes_per_generation
        if isinstance(e, AdaptiveBudget):
            starts: Any = lambda n: self.domain.draw_starts(self.episode_rng, n)  # noqa: E731
        else:
            starts = self.domain.draw_starts(self.episode_rng, e)
        estimates, returns = run_generation(
            self.allocator, networks, self.domain, e, self.allocator_rng, starts
        )
        fitness = ranked_fitness(estimates.mean, estimates.count)
        for (_, genome), f in zip(genomes, fitness, strict=True):
            genome.fitness = float(f)
        self.history.append(returns)
        self.estimates.append(estimates)

    @property
    def online_mean_return(self) -> float:
        """Mean return per episode over every generation so far."""
        return float(np.concatenate(self.history).mean()) if self.history else float("nan")


def make_eval_genomes(
    domain: Any,
    allocator: EvaluationAllocator,
    episodes_per_generation: int | AdaptiveBudget,
    rng: np.random.Generator,
) -> GenomeEvaluator:
    """An ``eval_genomes(genomes, config)`` callback for ``neat.Population.run``.

    Args:
        domain: runs a :class:`Network` per episode (``draw_starts``, ``episode``,
            ``n_inputs``, ``n_outputs``): a built-in domain's compiled kernels.
        allocator: spreads each generation's episodes over the genomes.
        episodes_per_generation: the per-generation budget, at least 1; or an
            :class:`~evalloc.runtime.budget.AdaptiveBudget`, which ends each generation
            by its rule (then run one generation at a time while ``not
            budget.exhausted``: ``population.run(eval_genomes, 1)``).
        rng: the allocator's and the episodes' randomness (split into two streams).

    Returns:
        The callback; its ``history`` keeps every episode's return.

    Example::

        eval_genomes = make_eval_genomes(domain, make_allocator("ie"), 10_000, rng)
        winner = neat.Population(config).run(eval_genomes, 100)
    """
    return GenomeEvaluator(domain, allocator, episodes_per_generation, rng)
