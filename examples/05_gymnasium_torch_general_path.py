"""The general path: any gymnasium environment, any torch policy (CartPole-v1 here).

``GymDomain`` gives any environment the interface the on-line loop drives: an
episode's randomness is the seed of ``env.reset``, and ``episode(policy, seed)`` steps
until the episode ends. The ES perturbs the torch module's parameters; an ELU network
has no compiled counterpart, so each candidate runs as a torch callable (a plain
``Linear``/``Tanh`` stack would run as a compiled Network instead).

Run:  python examples/05_gymnasium_torch_general_path.py [--generations 15]
"""

import argparse

import numpy as np
import torch

from evalloc.allocators import make_allocator
from evalloc.domains.generic import GymDomain
from evalloc.runtime import run_online
from evalloc.searchers.es import EvolutionStrategy

parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("--generations", type=int, default=15, help="generations of the ES")
args = parser.parse_args()

domain = GymDomain("CartPole-v1")  # 4 inputs, 2 actions (argmax of the outputs)
torch.manual_seed(0)  # the module's initial weights are the user's
policy = torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.ELU(), torch.nn.Linear(16, 2))
searcher = EvolutionStrategy(
    domain.n_inputs,
    domain.n_outputs,
    np.random.default_rng(0),
    population=20,
    sigma=0.2,
    learning_rate=0.1,
    module=policy,
)
record = run_online(
    searcher,
    make_allocator("softmax", tau=50.0),
    domain,
    generations=args.generations,
    episodes_per_generation=100,
    seed=0,
    champion_episodes=20,
    callback=lambda g: print(f"generation {g.generation}: on-line {g.mean_return:6.1f}"),
)
print(f"on-line reward per episode {record.online_mean_return:.1f} (500 is the maximum)")
print(f"champion over 20 further episodes {record.champion_mean_return:.1f}")
