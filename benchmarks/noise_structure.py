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
from evalloc.domains.mountain_car import MAX_STEPS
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


RULES = {
    "ie own": ("ie", {"alpha": 20}),
    "ie pooled": ("ie", {"alpha": 20, "std_estimate": "pooled"}),
    "moderated-ie": ("moderated-ie", {}),
    "thompson": ("thompson", {}),
}


def _evolve(domain, searcher, rule: tuple[str, dict], rng, generations: int, episodes: int):
    """Yield ``(generation, nets, allocator)`` of NEAT evolving under ``rule`` (each
    generation's episodes in a plain select/observe loop), before each tell."""
    from evalloc.allocators import make_allocator

    for g in range(generations):
        nets = [searcher.policy(c) for c in searcher.ask()]
        alloc = make_allocator(rule[0], **rule[1])
        _generation(alloc, nets, domain, domain.draw_starts(rng, episodes), rng)
        yield g, nets, alloc
        searcher.tell(alloc.estimates())


def bench_frozen(seeds: list[int], at: list[int], population: int, episodes: int) -> None:
    from evalloc.allocators import make_allocator
    from evalloc.bandits import Population

    domain = get_domain("mountain-car")
    print("| NEAT seed | generation | candidates that time out | rule | within-generation "
          "regret | episodes on candidates timing out > 1% |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for seed in seeds:
        searcher = make_searcher("neat", domain, population=population,
                                 rng=np.random.default_rng(seed))  # fmt: skip
        rng = np.random.default_rng(seed + 7777)
        pooled = RULES["ie pooled"]
        for g, nets, _ in _evolve(domain, searcher, pooled, rng, max(at) + 1, episodes):
            if g not in at:
                continue
            table = np.stack(
                [domain.episodes(n, domain.draw_starts(rng, episodes))[0] for n in nets]
            )
            mu, sd = table.mean(axis=1), table.std(axis=1)
            fails = (table <= -MAX_STEPS).mean(axis=1) > 0.01  # at the step cap
            for name, (alloc, params) in RULES.items():
                regret, spent = [], []
                for rep in range(4):
                    cols = np.random.default_rng(rep).permutation(table.shape[1])
                    pop = Population("mountain-car", mu, sd, table[:, cols])
                    res = simulate(make_allocator(alloc, **params), pop, np.random.default_rng(rep))
                    regret.append(res.regret)
                    spent.append(res.pulls[fails].sum())
                print(f"| {seed} | {g} | {int(fails.sum())} | {name} | {np.mean(regret):,.0f} | "
                      f"{np.mean(spent):,.0f} |", flush=True)  # fmt: skip


def bench_selection(seeds: list[int], at: list[int], population: int, episodes: int) -> None:
    domain = get_domain("mountain-car")
    print("| rule | NEAT seed | generation | true mean of NEAT's 20 best by estimate | true "
          "mean of the true 20 best | fewest episodes among the 20 by estimate |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for name in ("ie pooled", "moderated-ie"):
        for seed in seeds:
            searcher = make_searcher("neat", domain, population=population,
                                     rng=np.random.default_rng(seed))  # fmt: skip
            rng = np.random.default_rng(seed + 7777)
            truth_rng = np.random.default_rng(seed + 999)
            for g, nets, alloc in _evolve(
                domain, searcher, RULES[name], rng, max(at) + 1, episodes
            ):
                if g not in at:
                    continue
                true = np.array(
                    [domain.episodes(n, domain.draw_starts(truth_rng, 300))[0].mean() for n in nets]
                )
                est = alloc.estimates()
                keep = max(1, population // 5)  # NEAT's survival threshold, 0.2
                top = np.argsort(-est.mean, kind="stable")[:keep]
                print(f"| {name} | {seed} | {g} | {true[top].mean():.1f} | "
                      f"{np.sort(true)[-keep:].mean():.1f} | {int(est.count[top].min())} |",
                      flush=True)  # fmt: skip


def _protocol_run(
    allocator: str, params: dict, seed: int, oracle: bool, size: dict[str, int]
) -> float:
    """On-line mean return of one run at the paper's protocol; with ``oracle`` NEAT is
    told each candidate's mean over 100 fresh episodes instead of the estimates."""
    from evalloc.core.records import Estimates
    from evalloc.experiments.config import RunConfig
    from evalloc.experiments.execute import build_parts
    from evalloc.runtime import run_online

    config = RunConfig(domain="mountain-car", searcher="neat", allocator=allocator,
                       seed=seed, allocator_params=params, **size)  # fmt: skip
    domain, searcher, alloc, _, loop_seed = build_parts(config)
    if oracle:
        told = searcher.tell
        truth_rng = np.random.default_rng(10_000 + seed)

        def tell(estimates: Estimates) -> None:
            cands = searcher.ask()
            k = len(cands)
            mean = np.array([domain.episodes(searcher.policy(c),
                                             domain.draw_starts(truth_rng, 100))[0].mean()
                             for c in cands])  # fmt: skip
            told(Estimates(mean=mean, count=np.full(k, 100), std=np.zeros(k), sem=np.zeros(k)))

        searcher.tell = tell  # this searcher only: the allocator still earns every return
    record = run_online(searcher, alloc, domain, generations=config.generations,
                        episodes_per_generation=config.episodes_per_generation,
                        seed=loop_seed, champion_episodes=0)  # fmt: skip
    return float(np.mean(record.returns))


def bench_handoff(seeds: list[int], size: dict[str, int]) -> None:
    from scipy import stats

    out: dict[tuple[str, bool], list[float]] = {}
    for name in ("moderated-ie", "ie pooled"):
        for oracle in (False, True):
            out[name, oracle] = [_protocol_run(*RULES[name], s, oracle, size) for s in seeds]
            x = np.array(out[name, oracle])
            print(f"{name:>12}, {'oracle' if oracle else 'own'} hand-off: {x.mean():.2f} per "
                  f"episode ({', '.join(f'{v:.2f}' for v in x)})", flush=True)  # fmt: skip
    for oracle in (False, True):
        d = np.array(out["moderated-ie", oracle]) - np.array(out["ie pooled", oracle])
        half = stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)
        print(f"moderated-ie - ie pooled, {'oracle' if oracle else 'own'} hand-off: "
              f"{d.mean():+.2f} [{d.mean() - half:+.2f}, {d.mean() + half:+.2f}] per episode, "
              f"paired t p = {stats.ttest_1samp(d, 0.0).pvalue:.2g}")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("part", choices=["neat", "bandits", "frozen", "selection", "handoff"])
    p.add_argument("--generations", type=int, help="neat: 10; handoff: the paper's 100")
    p.add_argument("--population", type=int, default=100)
    p.add_argument("--episodes", type=int, default=10_000)
    p.add_argument("--seeds", type=int, default=60)
    p.add_argument("--neat-seeds", help="comma-separated NEAT seeds (frozen, selection, "
                   "handoff); keep them apart from the paper report's 0-24")  # fmt: skip
    p.add_argument("--at", help="comma-separated generations (frozen, selection)")
    a = p.parse_args()
    default_seeds = {
        "frozen": "100,101",
        "selection": "200,201",
        "handoff": "100,101,102,103,104,105",
    }
    default_at = {"frozen": "3,10,30", "selection": "5,15,30"}
    neat_seeds = [int(x) for x in (a.neat_seeds or default_seeds.get(a.part, "0")).split(",")]
    at = [int(x) for x in (a.at or default_at.get(a.part, "0")).split(",")]
    began = time.perf_counter()
    if a.part == "neat":
        bench_neat(a.generations or 10, a.population, a.episodes)
    elif a.part == "bandits":
        bench_bandits(a.seeds)
    elif a.part == "frozen":
        bench_frozen(neat_seeds, at, a.population, a.episodes)
    elif a.part == "selection":
        bench_selection(neat_seeds, at, a.population, a.episodes)
    else:
        size = {"population": a.population, "episodes_per_generation": a.episodes}
        if a.generations:
            size["generations"] = a.generations
        bench_handoff(neat_seeds, size)
    print(f"\n({time.perf_counter() - began:.0f} s)")


if __name__ == "__main__":
    main()
