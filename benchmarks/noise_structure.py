"""How alike the candidates' noise is, and where each allocator's regret comes from.

The measurements behind docs/design.md, "Own or pooled deviation":

- ``neat``: NEAT (the paper's settings) in both domains. Every generation is evaluated
  twice over: uniformly (100 episodes per candidate, so each candidate's deviation is
  known to about 7%), giving the spread of the candidates' true noise and Smyth's
  (2004) prior degrees of freedom d0 fitted to it; and by interval estimation (own
  deviation), giving how many episodes most candidates get and the d0 fitted to what an
  allocator sees. The population evolves under the uniform evaluation (off-line NEAT).
- ``bandits``: the three families of :mod:`evalloc.bandits` at K = 100, e = 10,000, on
  design seeds 0 .. seeds - 1: d0 of the true noise, and for IE (own, pooled) and
  ``moderated-ie`` the mean and median regret, the share of generations in which the
  best arm was given at most two episodes ("lost" generations) and the share of the
  mean regret they carry.

Run:  python benchmarks/noise_structure.py neat [--generations 10]
      python benchmarks/noise_structure.py bandits [--seeds 60]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from evalloc.allocators.base import RunningStats
from evalloc.allocators.interval_estimation import IntervalEstimation
from evalloc.allocators.moderated import ModeratedIntervalEstimation, fit_variance_prior
from evalloc.bandits import FAMILIES, simulate
from evalloc.domains import get_domain
from evalloc.searchers import make_searcher


def _fit(count: np.ndarray, m2: np.ndarray) -> tuple[float, float]:
    d0, s0 = fit_variance_prior(count, m2)
    return d0, s0


def _spread(stds: np.ndarray) -> float:
    """Ratio of the 90th to the 10th percentile of the candidates' deviations."""
    s = stds[np.isfinite(stds) & (stds > 0)]
    return float(np.percentile(s, 90) / np.percentile(s, 10)) if s.size > 2 else math.nan


def _generation(alloc, nets, domain, starts, rng) -> RunningStats:
    alloc.start(len(nets), starts.shape[0])
    for j in range(starts.shape[0]):
        i = alloc.select(rng)
        alloc.observe(i, float(domain.episode(nets[i], starts[j])[0]))
    return alloc.stats


def bench_neat(generations: int, population: int, episodes: int) -> None:
    print(
        "| domain | generation | true deviation p90/p10 | d0, true noise | zero-spread "
        "candidates | IE own: candidates with <= 5 episodes | IE own: d0 of what it sees |"
    )
    print("|---|---|---|---|---|---|---|")
    for name in ("mountain-car", "scheduling"):
        domain = get_domain(name)
        searcher = make_searcher("neat", domain, population=population,
                                 rng=np.random.default_rng(0))  # fmt: skip
        rng = np.random.default_rng(1)
        for g in range(generations):
            nets = [searcher.policy(c) for c in searcher.ask()]
            uni = IntervalEstimation(alpha=20)  # only its statistics: the choice is below
            uni.start(len(nets), episodes)
            per = episodes // len(nets)
            starts = domain.draw_starts(rng, episodes)
            for i, net in enumerate(nets):
                for j in range(per):
                    uni.record(i, float(domain.episode(net, starts[i * per + j])[0]))
            s = uni.stats
            true_std = uni.estimates().std
            d0_true, _ = _fit(s.count, s.m2)
            zero = int(np.sum(s.m2 == 0.0))
            ie = _generation(IntervalEstimation(alpha=20), nets, domain,
                             domain.draw_starts(rng, episodes), rng)  # fmt: skip
            few = float(np.mean(ie.count <= 5))
            d0_seen, _ = _fit(ie.count, ie.m2)
            print(
                f"| {name} | {g + 1} | {_spread(true_std):.2f} | {d0_true:.1f} | {zero} | "
                f"{few:.2f} | {d0_seen:.1f} |",
                flush=True,
            )
            searcher.tell(uni.estimates())


def bench_bandits(seeds: int) -> None:
    rules = {
        "ie(20) own": lambda: IntervalEstimation(alpha=20),
        "ie(20) pooled": lambda: IntervalEstimation(alpha=20, std_estimate="pooled"),
        "moderated-ie": ModeratedIntervalEstimation,
    }
    print(
        "| family | d0, true noise | rule | mean regret | median regret | lost generations "
        "(best arm <= 2 episodes) | their share of the mean regret |"
    )
    print("|---|---|---|---|---|---|---|")
    for family, make in FAMILIES.items():
        regrets: dict[str, list[float]] = {n: [] for n in rules}
        lost: dict[str, list[bool]] = {n: [] for n in rules}
        d0s = []
        for s in range(seeds):
            pop = make(np.random.default_rng(s))
            k = pop.n_arms
            m2 = (
                (pop.rewards[:, :100] - pop.rewards[:, :100].mean(axis=1, keepdims=True)) ** 2
            ).sum(1)
            d0s.append(_fit(np.full(k, 100), m2)[0])
            for name, factory in rules.items():
                res = simulate(factory(), pop, np.random.default_rng(5000 + s))
                regrets[name].append(res.regret)
                lost[name].append(bool(res.pulls[pop.best_arm] <= 2))
        for name in rules:
            r = np.array(regrets[name])
            bad = np.array(lost[name])
            print(
                f"| {family} | {np.median(d0s):.2f} | {name} | {r.mean():,.0f} | "
                f"{np.median(r):,.0f} | {bad.mean():.2f} | {r[bad].sum() / r.sum():.2f} |",
                flush=True,
            )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("part", choices=["neat", "bandits"])
    p.add_argument("--generations", type=int, default=10)
    p.add_argument("--population", type=int, default=100)
    p.add_argument("--episodes", type=int, default=10_000)
    p.add_argument("--seeds", type=int, default=60)
    a = p.parse_args()
    began = time.perf_counter()
    if a.part == "neat":
        bench_neat(a.generations, a.population, a.episodes)
    else:
        bench_bandits(a.seeds)
    print(f"\n({time.perf_counter() - began:.0f} s)")


if __name__ == "__main__":
    main()
