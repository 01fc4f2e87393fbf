"""A noisy toy domain for searcher tests: fit a linear map, one noisy episode at a time.

The "episode" of a policy network is minus its squared error against a fixed target
map over a few probe inputs, plus Gaussian noise drawn with the episode's start, so
the noise-free fitness of any candidate is known and the optimum is 0.
"""

from __future__ import annotations

import numpy as np

from evalloc.allocators import make_allocator

ALLOCATOR_PARAMS = {"uniform": {}, "egreedy": {}, "softmax": {"tau": 1.0}, "ie": {}}


class NoisyLinearFit:
    """A tiny stand-in for a domain (n_inputs, n_outputs, draw_starts, episode)."""

    name = "noisy-linear-fit"

    def __init__(self, n_inputs: int = 3, n_outputs: int = 2, noise: float = 1.0) -> None:
        self.n_inputs, self.n_outputs, self.noise = n_inputs, n_outputs, noise
        self.probes = np.vstack([np.eye(n_inputs), np.zeros(n_inputs)])
        target = np.random.default_rng(123).uniform(-1, 1, (n_outputs, n_inputs + 1))
        self.targets = self.probes @ target[:, :-1].T + target[:, -1]

    def true_fitness(self, net) -> float:
        outs = np.array([net.forward(x) for x in self.probes])
        return -float(np.sum((outs - self.targets) ** 2))

    def draw_starts(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.normal(0.0, self.noise, size=n)

    def episode(self, net, start: float) -> tuple[float, int]:
        return self.true_fitness(net) + float(start), 1


def allocator(name: str):
    """One of the paper's allocators with settings suited to the toy's unit noise."""
    return make_allocator(name, **ALLOCATOR_PARAMS[name])
