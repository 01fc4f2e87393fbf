"""Allocators beyond the paper: scale-free, horizon-aware, with priors and parallel workers.

Whiteson and Stone's allocators (GECCO 2006) need a parameter tuned to each domain's
reward scale and start every generation from nothing. This script shows, in about a
minute:

1. the new allocators (Ada-UCB, MOSS, the online knowledge gradient, truncated Thompson
   sampling, interval estimation with moderated deviations) against interval estimation
   on simulated generations of the paper's size, with one setting for every family;
2. the cost of k = 8 parallel workers (picks pending while others run);
3. NEAT in mountain car with Thompson sampling and a prior inherited from the parents,
   through the ordinary on-line loop.

The full measurements are in benchmarks/allocator_comparison.py.

Run:  python examples/07_beyond_the_paper.py [--generations 20]
"""

import argparse

import numpy as np

from evalloc.allocators.interval_estimation import IntervalEstimation
from evalloc.allocators.knowledge_gradient import KnowledgeGradient
from evalloc.allocators.moderated import ModeratedIntervalEstimation
from evalloc.allocators.moss import MOSS, AdaUCB
from evalloc.allocators.thompson import ThompsonSampling
from evalloc.bandits import FAMILIES, simulate
from evalloc.domains import get_domain
from evalloc.priors import LineagePrior
from evalloc.runtime import run_online
from evalloc.searchers import make_searcher

ALLOCATORS = {
    "ie (alpha 20)": IntervalEstimation,
    "ada-ucb": AdaUCB,
    "moss": MOSS,
    "kg": KnowledgeGradient,
    "thompson": ThompsonSampling,
    "moderated-ie": ModeratedIntervalEstimation,
}


def bandits(generations: int) -> None:
    print("Cumulative reward per generation, mean over generations (K = 100, e = 10,000)")
    for family, make in FAMILIES.items():
        totals = {name: [] for name in ALLOCATORS}
        for g in range(generations):
            population = make(np.random.default_rng(g))  # common random numbers
            for name, cls in ALLOCATORS.items():
                result = simulate(cls(), population, np.random.default_rng(100 + g))
                totals[name].append(result.total_reward)
        ie = np.array(totals["ie (alpha 20)"])
        print(f"  {family}")
        for name, t in totals.items():
            d = np.array(t) - ie
            print(
                f"    {name:14s} {np.mean(t):14,.0f}   vs ie: {d.mean():+9,.0f} "
                f"± {d.std(ddof=1) / np.sqrt(d.size):7,.0f}"
            )


def parallel(generations: int) -> None:
    print("\nThompson sampling with 8 workers (7 picks pending at every choice)")
    loss = []
    for g in range(generations):
        population = FAMILIES["gaussian"](np.random.default_rng(g))
        seq = simulate(ThompsonSampling(), population, np.random.default_rng(g))
        par = simulate(ThompsonSampling(), population, np.random.default_rng(g), workers=8)
        loss.append(seq.total_reward - par.total_reward)
    print(f"  loss per generation: {np.mean(loss):,.0f} ± {np.std(loss) / np.sqrt(len(loss)):,.0f}")


def neat_with_a_prior() -> None:
    print("\nNEAT in mountain car, 4 generations of 50 candidates x 1,000 episodes")
    domain = get_domain("mountain-car")
    for name, alloc, prior in (
        ("ie (alpha 20)", IntervalEstimation(), None),
        ("thompson + lineage prior", ThompsonSampling(), LineagePrior()),
        ("moderated-ie", ModeratedIntervalEstimation(), None),
    ):
        neat = make_searcher("neat", domain, population=50, rng=np.random.default_rng(0))
        record = run_online(
            neat, alloc, domain, generations=4, episodes_per_generation=1000, seed=0,
            champion_episodes=100, prior=prior,
        )  # fmt: skip
        print(
            f"  {name:26s} mean return while learning {record.online_mean_return:8.1f}, "
            f"champion {record.champion_mean_return:8.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--generations", type=int, default=10)
    args = parser.parse_args()
    bandits(args.generations)
    parallel(args.generations)
    neat_with_a_prior()


if __name__ == "__main__":
    main()
