"""One mountain-car generation of the paper's size: evalloc's NEAT against neat-python.

A generation as in Whiteson and Stone 2006 (section 4): 100 networks, 10,000 episodes
allocated round robin (off-line NEAT, the Uniform allocator), then reproduction.

- evalloc: :class:`~evalloc.searchers.neat.NEAT` compiles each genome to a ``Network``
  and ``get_domain("mountain-car").episode`` runs each episode in compiled code.
- neat-python 2.0.0, the tool a user would otherwise pick: ``Population.run`` for one
  generation, with a fitness function that builds ``FeedForwardNetwork.create`` per
  genome and drives ``gymnasium.make("evalloc/MountainCar-v0")`` step by step with
  ``activate``, then neat-python's own reproduction and speciation. Its config mirrors
  ``NEATConfig.mountain_car()`` where the two libraries have the same setting.

Both sides evaluate the *same* population (evalloc's genomes copied gene for gene into
neat-python genomes, with NEAT's steepened sigmoid registered as an activation) on the
*same* episodes (start states and round-robin order), and the script checks that the
shared episodes return identical values. A whole neat-python generation takes many
minutes, so by default it runs the first ``--fraction`` of the episodes (each genome
once at 0.01) and its episode time is scaled up by the ratio of environment steps
(the full generation's steps are known from the evalloc side: same policies, same
starts). Both sides are measured in the same run, after numba's compilation is warmed.

Usage::

    python benchmarks/neat_generation.py                 # the first generation
    python benchmarks/neat_generation.py --evolve 10     # a generation evolved 10 times
    python benchmarks/neat_generation.py --fraction 1.0  # neat-python in full (slow)
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from typing import Any

import gymnasium
import neat
import numpy as np

from evalloc.allocators import make_allocator
from evalloc.domains import Domain, get_domain
from evalloc.networks import SIGMOID_SLOPE
from evalloc.searchers.neat import NEAT, Genome, NEATConfig

POPULATION = 100
EPISODES = 10_000

NEAT_PYTHON_CONFIG = """
[NEAT]
fitness_criterion      = max
fitness_threshold      = 0.0
no_fitness_termination = True
pop_size               = {population}
reset_on_extinction    = False

[DefaultGenome]
num_inputs  = {n_inputs}
num_outputs = {n_outputs}
num_hidden  = 0
feed_forward = True
initial_connection = full_direct
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient   = 2.0
conn_add_prob    = {add_link}
conn_delete_prob = 0.0
node_add_prob    = {add_node}
node_delete_prob = 0.0
single_structural_mutation = True
activation_default     = evalloc_sigmoid
activation_options     = evalloc_sigmoid
activation_mutate_rate = 0.0
aggregation_default     = sum
aggregation_options     = sum
aggregation_mutate_rate = 0.0
bias_init_mean     = 0.0
bias_init_stdev    = 0.5
bias_init_type     = uniform
bias_max_value     = 30.0
bias_min_value     = -30.0
bias_mutate_power  = {power}
bias_mutate_rate   = {perturb}
bias_replace_rate  = {replace}
weight_init_mean    = 0.0
weight_init_stdev   = 0.5
weight_init_type    = uniform
weight_max_value    = 30.0
weight_min_value    = -30.0
weight_mutate_power = {power}
weight_mutate_rate  = {perturb}
weight_replace_rate = {replace}
response_init_mean    = 1.0
response_init_stdev   = 0.0
response_max_value    = 1.0
response_min_value    = 1.0
response_mutate_power = 0.0
response_mutate_rate  = 0.0
response_replace_rate = 0.0
enabled_default     = True
enabled_mutate_rate = 0.0

[DefaultSpeciesSet]
compatibility_threshold = {threshold}

[DefaultStagnation]
species_fitness_func = max
max_stagnation       = {dropoff}
species_elitism      = 1

[DefaultReproduction]
elitism            = 1
survival_threshold = {survival}
min_species_size   = 1
"""


def evalloc_sigmoid(z: float) -> float:
    """NEAT's steepened sigmoid, as ``networks.SIGMOID`` computes it."""
    return 1.0 / (1.0 + np.exp(-SIGMOID_SLOPE * z))


def neat_python_config(n_inputs: int, n_outputs: int, config: NEATConfig) -> neat.Config:
    """A neat-python config with the settings of ``config`` where both libraries have them."""
    text = NEAT_PYTHON_CONFIG.format(
        population=POPULATION,
        n_inputs=n_inputs,
        n_outputs=n_outputs,
        add_link=config.add_link_prob,
        add_node=config.add_node_prob,
        power=config.weight_mutation_power,
        # neat-python draws per gene: perturbed with one rate, replaced with another.
        perturb=config.weight_mutation_prob * config.weight_perturb_prob,
        replace=config.weight_mutation_prob * (1 - config.weight_perturb_prob),
        threshold=config.compatibility_threshold,
        dropoff=config.dropoff_age,
        survival=config.survival_threshold,
    )
    with tempfile.NamedTemporaryFile("w", suffix=".ini", delete=False) as f:
        f.write(text)
    try:
        np_config = neat.Config(
            neat.DefaultGenome,
            neat.DefaultReproduction,
            neat.DefaultSpeciesSet,
            neat.DefaultStagnation,
            f.name,
        )
    finally:
        os.unlink(f.name)
    np_config.genome_config.add_activation("evalloc_sigmoid", evalloc_sigmoid)
    return np_config


def to_neat_python(genome: Genome, key: int) -> neat.DefaultGenome:
    """The same network as a neat-python genome (inputs -1..-n, outputs 0..m-1)."""
    n_in = genome.n_inputs

    def node_key(node: int) -> int:
        if node < n_in:
            return -node - 1
        if node < n_in + genome.n_outputs:
            return node - n_in
        return node  # hidden ids are above every output key

    g = neat.DefaultGenome(key)
    for node, bias in zip(genome.node_id.tolist(), genome.bias.tolist(), strict=True):
        gene = neat.DefaultNodeGene(node_key(node))
        gene.bias, gene.response, gene.time_constant = bias, 1.0, 1.0
        gene.activation, gene.aggregation = "evalloc_sigmoid", "sum"
        g.nodes[gene.key] = gene
    for k, s, t, w, on in zip(
        genome.innovation.tolist(),
        genome.source.tolist(),
        genome.target.tolist(),
        genome.weight.tolist(),
        genome.enabled.tolist(),
        strict=True,
    ):
        gene = neat.DefaultConnectionGene((node_key(s), node_key(t)), innovation=k)
        gene.weight, gene.enabled = w, on
        g.connections[gene.key] = gene
    return g


def evalloc_generation(
    searcher: NEAT, domain: Domain, starts: np.ndarray, rng: np.random.Generator
) -> dict[str, Any]:
    """One generation the evalloc way; returns the timings and what each episode did."""
    allocator = make_allocator("uniform")
    choices = np.empty(EPISODES, dtype=np.int64)
    returns = np.empty(EPISODES)
    lengths = np.empty(EPISODES, dtype=np.int64)
    t0 = time.perf_counter()
    genomes = searcher.ask()
    policies = [searcher.policy(g) for g in genomes]
    t1 = time.perf_counter()
    allocator.start(len(genomes), EPISODES)
    episode, select, observe = domain.episode, allocator.select, allocator.observe
    for j in range(EPISODES):
        i = select(rng)
        ret, n = episode(policies[i], starts[j])
        observe(i, ret)
        choices[j], returns[j], lengths[j] = i, ret, n
    t2 = time.perf_counter()
    searcher.tell(allocator.estimates())
    t3 = time.perf_counter()
    return {
        "networks": t1 - t0,
        "episodes": t2 - t1,
        "reproduction": t3 - t2,
        "choices": choices,
        "returns": returns,
        "lengths": lengths,
    }


def neat_python_generation(
    genomes: list[Genome],
    np_config: neat.Config,
    domain: Domain,
    starts: np.ndarray,
    choices: np.ndarray,
    n_episodes: int,
) -> dict[str, Any]:
    """One generation the neat-python way, on the first ``n_episodes`` episodes."""
    population = neat.Population(np_config)
    population.population = {k + 1: to_neat_python(g, k + 1) for k, g in enumerate(genomes)}
    population.species = np_config.species_set_type(
        np_config.species_set_config, population.reporters
    )
    population.species.speciate(np_config, population.population, 0)
    top = max(int(g.innovation.max()) for g in genomes)
    population.reproduction.innovation_tracker.global_counter = top + 1
    env = gymnasium.make("evalloc/MountainCar-v0")
    encode = domain.encode
    timing: dict[str, Any] = {}

    def eval_genomes(items: list[tuple[int, neat.DefaultGenome]], config: neat.Config) -> None:
        t0 = time.perf_counter()
        nets = [neat.nn.FeedForwardNetwork.create(g, config) for _, g in items]
        t1 = time.perf_counter()
        totals, counts = np.zeros(len(items)), np.zeros(len(items))
        returns = np.empty(n_episodes)
        steps = 0
        for j in range(n_episodes):
            i = choices[j]
            obs, _ = env.reset(options={"start": starts[j]})
            total, done = 0.0, False
            while not done:
                action = int(np.argmax(nets[i].activate(encode(obs))))
                obs, reward, terminated, truncated, _ = env.step(action)
                total += float(reward)
                steps += 1
                done = terminated or truncated
            returns[j] = total
            totals[i] += total
            counts[i] += 1
        for k, (_, g) in enumerate(items):
            g.fitness = totals[k] / counts[k]
        timing.update(networks=t1 - t0, episodes=time.perf_counter() - t1)
        timing.update(returns=returns, steps=steps)

    t0 = time.perf_counter()
    population.run(eval_genomes, 1)
    timing["reproduction"] = time.perf_counter() - t0 - timing["networks"] - timing["episodes"]
    return timing


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fraction", type=float, default=0.01, help="of neat-python's episodes")
    parser.add_argument("--evolve", type=int, default=0, help="generations to evolve first")
    args = parser.parse_args()
    if not POPULATION / EPISODES <= args.fraction <= 1:
        parser.error(f"--fraction must be in [{POPULATION / EPISODES}, 1] (each genome once)")

    domain = get_domain("mountain-car")
    config = NEATConfig.mountain_car()
    rng = np.random.default_rng(args.seed)
    searcher = NEAT(domain.n_inputs, domain.n_outputs, rng=rng, config=config)
    domain.episode(searcher.policy(searcher.ask()[0]), domain.draw_starts(rng, 1)[0])  # JIT
    for _ in range(args.evolve):
        evalloc_generation(searcher, domain, domain.draw_starts(rng, EPISODES), rng)

    genomes = list(searcher.ask())
    starts = domain.draw_starts(rng, EPISODES)
    ours = evalloc_generation(searcher, domain, starts, rng)
    n_theirs = round(args.fraction * EPISODES)
    theirs = neat_python_generation(
        genomes, neat_python_config(domain.n_inputs, domain.n_outputs, config), domain,
        starts, ours["choices"], n_theirs,
    )  # fmt: skip

    shared = np.array_equal(theirs["returns"], ours["returns"][:n_theirs])
    all_steps = int(ours["lengths"].sum())
    scale = all_steps / theirs["steps"]
    their_episodes = theirs["episodes"] * scale
    ours_total = ours["networks"] + ours["episodes"] + ours["reproduction"]
    theirs_total = theirs["networks"] + their_episodes + theirs["reproduction"]

    print(
        f"mountain car, generation {args.evolve} of NEAT (seed {args.seed}): {POPULATION} "
        f"networks, {EPISODES:,} episodes ({all_steps:,} steps), then reproduction"
    )
    print(f"{'':24}{'networks':>12}{'episodes':>12}{'reproduction':>14}{'generation':>12}")
    print(
        f"{'evalloc NEAT':24}{ours['networks'] * 1e3:10.1f}ms{ours['episodes']:11.3f}s"
        f"{ours['reproduction'] * 1e3:12.1f}ms{ours_total:11.3f}s"
    )
    print(
        f"{'neat-python ' + neat.__version__:24}{theirs['networks'] * 1e3:10.1f}ms"
        f"{their_episodes:11.1f}s{theirs['reproduction'] * 1e3:12.1f}ms{theirs_total:11.1f}s"
    )
    print(
        f"neat-python ran {n_theirs:,} of the {EPISODES:,} episodes ({theirs['steps']:,} steps "
        f"in {theirs['episodes']:.1f}s, {theirs['episodes'] / theirs['steps'] * 1e6:.1f} us/step)"
        f", scaled by steps x{scale:.1f}; evalloc "
        f"{ours['episodes'] / all_steps * 1e9:.0f} ns/step including the allocator"
    )
    print(f"identical returns on the shared episodes: {'yes' if shared else 'NO'}")
    print(f"ratio (neat-python / evalloc), whole generation: {theirs_total / ours_total:,.0f}x")
    print(
        f"ratio, reproduction alone: {theirs['reproduction'] / ours['reproduction']:.1f}x; "
        f"episodes alone: {their_episodes / ours['episodes']:,.0f}x"
    )


if __name__ == "__main__":
    main()
