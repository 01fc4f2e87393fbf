"""Environment steps per second of each way to run a network policy in the two domains.

Paths, each driving the same network through the same episodes' draws:

- "kernel, episodes()": one compiled call runs every episode (``Domain.episodes``);
- "kernel, episode() per call": one Python call per episode, as the on-line loop calls
  it (``Domain.episode``), so the per-call overhead is included;
- "VectorEnv, 256 envs": ``gymnasium.make_vec(..., vectorization_mode=
  "vector_entry_point")`` stepped from Python with ``Domain.act_batch``;
- "gymnasium Env loop": ``gymnasium.make(...)`` (with gymnasium's default wrappers),
  one Python ``step`` per time step and ``Domain.act`` for the action: the baseline.

Policies: in mountain car a good one (``velocity_network``, about 52 steps per episode)
and a random 20-3 linear network (many episodes hit the 2,500-step cap); in scheduling
a fully connected 16-16 sigmoid network with random weights (NEAT's starting topology).
Each figure is the best of ``--repeats`` timings of about ``--seconds`` each, in CPU
time of this process (``time.process_time``): on a shared machine wall-clock time
would count the other processes' turns too. Targets on one core: the kernel at least
100x the gymnasium loop, and at least 10 million steps per second in mountain car for a
20-3 network.

Run:  python benchmarks/domain_throughput.py [--seconds 1.0] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from evalloc.domains import Domain, get_domain, run_episode
from evalloc.domains.mountain_car import velocity_network
from evalloc.networks import SIGMOID, Network, linear_n_params, linear_network

KERNEL_RATIO_TARGET = 100.0
MOUNTAIN_CAR_TARGET = 10e6  # steps per second
VECTOR_ENVS = 256


def best_rate(run: Callable[[int], int], n: int, seconds: float, repeats: int) -> float:
    """Steps per second of ``run(n) -> steps``, ``n`` grown until a run takes ``seconds``."""
    run(max(1, n // 100))  # compile and warm up
    while True:
        start = time.process_time()
        steps = run(n)
        elapsed = time.process_time() - start
        if elapsed >= seconds / 4:
            break
        n *= 2
    n = max(1, int(n * seconds / elapsed))
    rates = []
    for _ in range(repeats):
        start = time.process_time()
        steps = run(n)
        rates.append(steps / (time.process_time() - start))
    return max(rates)


def kernel_batch(domain: Domain, net: Network, starts: np.ndarray) -> Callable[[int], int]:
    def run(n: int) -> int:
        return int(domain.episodes(net, starts[:n])[1].sum())

    return run


def kernel_per_call(domain: Domain, net: Network, starts: np.ndarray) -> Callable[[int], int]:
    def run(n: int) -> int:
        episode = domain.episode
        return sum(episode(net, start)[1] for start in starts[:n])

    return run


def env_loop(domain: Domain, net: Network, starts: np.ndarray) -> Callable[[int], int]:
    env = domain.make_env()
    policy = domain.network_policy(net)

    def run(n: int) -> int:
        return sum(run_episode(env, policy, start=start)[1] for start in starts[:n])

    return run


def vector_env(domain: Domain, net: Network, starts: np.ndarray) -> Callable[[int], int]:
    envs = domain.make_vec(VECTOR_ENVS)

    def run(n: int) -> int:
        """``n`` steps of all sub-environments (autoresets included)."""
        obs, _ = envs.reset(options={"starts": starts[:VECTOR_ENVS]})
        for _ in range(n):
            obs, *_ = envs.step(domain.act_batch(net, obs))
        return n * VECTOR_ENVS

    return run


PATHS = {
    "kernel, episodes()": (kernel_batch, 1000),
    "kernel, episode() per call": (kernel_per_call, 1000),
    f"VectorEnv, {VECTOR_ENVS} envs": (vector_env, 100),
    "gymnasium Env loop": (env_loop, 2),
}


def policies(rng: np.random.Generator) -> list[tuple[Domain, str, Network]]:
    """The (domain, description, network) combinations benchmarked."""
    car = get_domain("mountain-car")
    scheduling = get_domain("scheduling")
    random_linear = linear_network(rng.normal(size=linear_n_params(20, 3)), 20, 3)
    edges = [(i, 16 + o, float(rng.normal())) for i in range(16) for o in range(16)]
    neat_start = Network.from_edges(16, list(range(16, 32)), edges, activation=SIGMOID)
    return [
        (car, "good: velocity_network (20-3)", velocity_network()),
        (car, "random linear 20-3", random_linear),
        (scheduling, "random sigmoid 16-16", neat_start),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="timings per figure (best kept)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    header = f"{'domain':<13} {'policy':<30} {'path':<27} {'steps/s':>12} {'x Env loop':>10}"
    print(header)
    print("-" * len(header))
    failures = []
    for domain, description, net in policies(rng):
        starts = domain.draw_starts(rng, 2_000_000 if domain.name == "mountain-car" else 200_000)
        rates = {
            path: best_rate(make(domain, net, starts), n, args.seconds, args.repeats)
            for path, (make, n) in PATHS.items()
        }
        baseline = rates["gymnasium Env loop"]
        for path, rate in rates.items():
            print(
                f"{domain.name:<13} {description:<30} {path:<27} {rate:>12,.0f} "
                f"{rate / baseline:>9.0f}x"
            )
        kernel = rates["kernel, episodes()"]
        if kernel < KERNEL_RATIO_TARGET * baseline:
            failures.append(f"{domain.name} {description}: kernel only {kernel / baseline:.0f}x")
        if domain.name == "mountain-car" and kernel < MOUNTAIN_CAR_TARGET:
            failures.append(f"{domain.name} {description}: kernel {kernel:,.0f} steps/s")
    print()
    print("targets met" if not failures else "targets missed: " + "; ".join(failures))


if __name__ == "__main__":
    main()
