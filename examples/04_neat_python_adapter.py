"""neat-python 2.0 with on-line evaluation: an allocator inside its eval_genomes.

neat-python owns its loop; ``make_eval_genomes`` gives it the callback. Each
generation the genomes are compiled to networks, interval estimation spreads the
episodes over them in the domain's compiled kernel, and every genome's fitness is its
average return. Requires neat-python (``pip install evalloc[adapters]``).

Run:  python examples/04_neat_python_adapter.py
"""

import tempfile
from pathlib import Path

import neat
import numpy as np

from evalloc.adapters.neat_python import genome_to_network, make_eval_genomes
from evalloc.allocators import make_allocator
from evalloc.domains import get_domain

CONFIG = """
[NEAT]
fitness_criterion = max
fitness_threshold = 0
no_fitness_termination = True
pop_size = 50
reset_on_extinction = False
seed = 1

[DefaultGenome]
num_inputs = 20
num_outputs = 3
num_hidden = 0
feed_forward = True
initial_connection = full
activation_default = sigmoid
activation_mutate_rate = 0.0
activation_options = sigmoid
aggregation_default = sum
aggregation_mutate_rate = 0.0
aggregation_options = sum
bias_init_mean = 0.0
bias_init_stdev = 1.0
bias_max_value = 30.0
bias_min_value = -30.0
bias_mutate_power = 0.5
bias_mutate_rate = 0.7
bias_replace_rate = 0.1
response_init_mean = 1.0
response_init_stdev = 0.0
response_max_value = 30.0
response_min_value = -30.0
response_mutate_power = 0.0
response_mutate_rate = 0.0
response_replace_rate = 0.0
weight_init_mean = 0.0
weight_init_stdev = 1.0
weight_max_value = 30
weight_min_value = -30
weight_mutate_power = 0.5
weight_mutate_rate = 0.8
weight_replace_rate = 0.1
enabled_default = True
enabled_mutate_rate = 0.01
conn_add_prob = 0.3
conn_delete_prob = 0.1
node_add_prob = 0.1
node_delete_prob = 0.05
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient = 0.5

[DefaultSpeciesSet]
compatibility_threshold = 3.0

[DefaultStagnation]
species_fitness_func = max
max_stagnation = 20
species_elitism = 2

[DefaultReproduction]
elitism = 2
survival_threshold = 0.2
"""

domain = get_domain("mountain-car")
with tempfile.TemporaryDirectory() as tmp:
    path = Path(tmp) / "neat.ini"
    path.write_text(CONFIG)
    config = neat.Config(
        neat.DefaultGenome,
        neat.DefaultReproduction,
        neat.DefaultSpeciesSet,
        neat.DefaultStagnation,
        str(path),
    )

rng = np.random.default_rng(0)
eval_genomes = make_eval_genomes(domain, make_allocator("ie", alpha=20), 2000, rng)
winner = neat.Population(config).run(eval_genomes, 15)

for g, returns in enumerate(eval_genomes.history):
    print(f"generation {g:2d}: on-line reward {returns.mean():8.1f}")
print(f"on-line reward per episode {eval_genomes.online_mean_return:.1f}")
score = domain.episodes(genome_to_network(winner, config), domain.draw_starts(rng, 1000))[0]
print(f"neat-python's best genome over 1,000 further episodes {score.mean():.1f}")
