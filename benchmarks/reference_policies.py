"""Mean episode return of the reference policies, with standard errors.

Mountain car: a uniformly random policy and the hand-written one that pushes in the
direction of the velocity (``velocity_policy``). Scheduling: a policy uniformly random
over the non-empty (type, age range) pairs and oldest-job-first (first come, first
served). Every policy runs in the gymnasium Env, one Python step at a time, on the same
``--episodes`` draws of its domain (so differences are paired), and the script prints
the mean return, its standard error, the spread and the mean episode length; then the
paired difference of the two policies of each domain. Finally the velocity policy as a
network (``velocity_network``) runs in the compiled kernel over many more episodes.

Run:  python benchmarks/reference_policies.py [--episodes 1000] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import gymnasium
import numpy as np

from evalloc.domains import Domain, Policy, get_domain, run_episode
from evalloc.domains import job_scheduling as scheduling
from evalloc.domains import mountain_car as car

PolicyFactory = Callable[[gymnasium.Env, np.random.Generator], Policy]

REFERENCE_POLICIES: dict[str, dict[str, PolicyFactory]] = {
    "mountain-car": {
        "uniformly random": lambda env, rng: car.random_policy(rng),
        "push with the velocity": lambda env, rng: car.velocity_policy,
    },
    "scheduling": {
        "random non-empty pair": lambda env, rng: scheduling.random_policy(rng),
        "oldest job first": lambda env, rng: scheduling.oldest_job_first(env),
    },
}


def env_returns(
    domain: Domain, factory: PolicyFactory, starts: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Returns and lengths of the policy ``factory`` builds, one episode per start."""
    env = domain.make_env()
    policy = factory(env, rng)
    results = [run_episode(env, policy, start=start) for start in starts]
    returns, lengths = zip(*results, strict=True)
    return np.array(returns), np.array(lengths)


def summary(values: np.ndarray) -> str:
    """``mean +- standard error`` with ddof=1."""
    return f"{values.mean():10.2f} +- {values.std(ddof=1) / math.sqrt(values.size):7.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=1000, help="episodes per policy")
    parser.add_argument("--kernel-episodes", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.episodes < 2:
        parser.error("--episodes must be at least 2 (for a standard error)")

    print(f"{args.episodes} episodes per policy, seed {args.seed}, Env path")
    print(
        f"{'domain':<13} {'policy':<24} {'mean return +- s.e.':>21} "
        f"{'std':>9} {'min':>8} {'max':>8} {'mean length':>12} {'seconds':>8}"
    )
    for name, policies in REFERENCE_POLICIES.items():
        domain = get_domain(name)
        rng = np.random.default_rng(args.seed)
        starts = domain.draw_starts(rng, args.episodes)
        measured = {}
        for label, factory in policies.items():
            began = time.perf_counter()
            returns, lengths = env_returns(domain, factory, starts, rng)
            seconds = time.perf_counter() - began
            measured[label] = returns
            print(
                f"{name:<13} {label:<24} {summary(returns):>21} {returns.std(ddof=1):9.2f} "
                f"{returns.min():8.0f} {returns.max():8.0f} {lengths.mean():12.1f} "
                f"{seconds:8.1f}"
            )
        (first, a), (second, b) = measured.items()
        print(f"{name:<13} {'paired difference':<24} {summary(b - a):>21}  ({second} - {first})")

    domain = get_domain("mountain-car")
    starts = domain.draw_starts(np.random.default_rng(args.seed + 1), args.kernel_episodes)
    returns, _ = domain.episodes(car.velocity_network(), starts)
    print(
        f"\nmountain-car velocity_network in the kernel, {args.kernel_episodes:,} episodes: "
        f"{summary(returns).strip()}"
    )


if __name__ == "__main__":
    main()
