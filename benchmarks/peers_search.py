"""evalloc's adaptive budget against the tools a user would pick instead, at equal episodes.

Two parts, each printing markdown tables:

- ``cma``: CMA-ES (population 20, linear policy, sigma0 0.5, 16,000 episodes per run) in
  both domains, every method on the same seeds: evalloc with the adaptive budget
  (``--budget adaptive``, cap 400) and each allocator that needs no per-domain setting;
  evalloc with the fixed budget at a sweep of ``e`` (the best ``e`` per domain, chosen on
  the design seeds, is the oracle to beat); pycma's ``NoiseHandler`` (UH-CMA-ES, Hansen
  et al. 2009); plain pycma with one episode per candidate; nevergrad's ``TBPSA``; and a
  racing baseline (Heidrich-Meisner and Igel 2009).
- ``neat``: NEAT at the paper's size (population 100, 10^6 episodes), the adaptive budget
  (cap 10,000) against the paper's fixed ``e`` = 10,000, interval estimation (alpha 20)
  in both.

The on-line reward is the mean return over every episode a run spent; the champion is
the method's own final recommendation scored over further episodes (evalloc: the last
generation's best estimate; pycma: its final mean; TBPSA: its recommendation). Paired
differences against the reference method with 95% t-intervals over seeds. Design seeds
(``--design-seeds``, default 100-104) are the ones the rule was designed on and the
oracle ``e`` is chosen on; the measurement uses held-out seeds (default 200-209).

Needs the ``peers`` extra (pycma, nevergrad): ``pip install -e ".[peers]"``.

Run:  python benchmarks/peers_search.py cma [--seeds 10] [--workers 2]
      python benchmarks/peers_search.py neat [--seeds 10] [--workers 2]
      python benchmarks/peers_search.py cma --episodes 800 --seeds 2 --design-seeds 1
          (a smoke size; tests/test_peers_search.py runs one)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from evalloc.domains import get_domain
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import execute_run
from evalloc.networks import linear_n_params, linear_network

DOMAINS = ("mountain-car", "scheduling")
# Allocators that need no per-domain setting (softmax's tau does; IE's alpha = 20 is
# the paper's for both domains; the others read the noise scale from the returns).
TUNING_FREE = ("ie", "thompson", "kg", "moss", "ada-ucb")
SIGMA0 = 0.5  # evalloc's CMAES default, used by every CMA-ES variant here


@dataclass(frozen=True)
class Task:
    """One run: a method in a domain with a seed, at a size."""

    method: str
    domain: str
    seed: int
    episodes: int
    population: int
    champion_episodes: int


@dataclass(frozen=True)
class Outcome:
    task: Task
    online: float
    champion: float
    generations: int
    seconds: float


# ------------------------------------------------------------------------ evalloc


def evalloc_run(task: Task) -> tuple[float, float, int]:
    """``evalloc-adaptive-<allocator>[-cap]``, ``evalloc-fixed-<allocator>-<e>``, or
    ``neat-adaptive``/``neat-fixed``."""
    parts = task.method.split("-")
    if parts[0] == "neat":
        searcher, allocator, budget = "neat", "ie", parts[1]
        cap = 10_000
    else:
        searcher, budget = "cma", parts[1]
        allocator = "-".join(parts[2:-1]) if budget == "fixed" else "-".join(parts[2:])
        cap = int(parts[-1]) if budget == "fixed" else 400
    sizes: dict[str, Any] = {"episodes_per_generation": min(cap, task.episodes)}
    if budget == "adaptive":
        sizes |= {"budget": "adaptive", "total_episodes": task.episodes}
    else:
        sizes |= {"total_episodes": task.episodes}
    config = RunConfig(
        domain=task.domain,
        searcher=searcher,
        allocator=allocator,
        seed=task.seed,
        population=task.population,
        champion_episodes=task.champion_episodes,
        searcher_params={} if searcher == "cma" else _neat_params(task.domain),
        **sizes,
    )
    result = execute_run(config)
    return result.online_mean_return, float(result.champion_returns.mean()), len(result.generations)


def _neat_params(domain: str) -> dict[str, Any]:
    from evalloc import paper

    return paper.settings("neat", domain)


# ------------------------------------------------------------------------ peers


class Episodes:
    """The episodes a peer spends: each one real and recorded, until the total is spent.

    ``__call__(x)`` runs one episode of the linear policy ``x`` from the next start of a
    stream drawn from the seed (the same stream for every peer) and returns its return;
    past the total it raises :class:`Spent`.
    """

    def __init__(self, domain: Any, seed: int, total: int) -> None:
        self.domain = domain
        self.rng = np.random.default_rng([seed, 1])
        self.total = total
        self.returns: list[float] = []
        self._starts: list[Any] = []

    def __call__(self, x: np.ndarray) -> float:
        if len(self.returns) >= self.total:
            raise Spent
        if not self._starts:
            self._starts = list(self.domain.draw_starts(self.rng, 64))[::-1]
        d = self.domain
        net = linear_network(np.asarray(x, dtype=np.float64), d.n_inputs, d.n_outputs)
        ret = float(d.episode(net, self._starts.pop())[0])
        self.returns.append(ret)
        return ret

    @property
    def left(self) -> int:
        return self.total - len(self.returns)


class Spent(Exception):
    """The run's episodes are spent."""


def champion_score(domain: Any, x: np.ndarray, seed: int, n: int) -> float:
    d = domain
    net = linear_network(np.asarray(x, dtype=np.float64), d.n_inputs, d.n_outputs)
    starts = d.draw_starts(np.random.default_rng([seed, 2]), n)
    return float(d.episodes(net, starts)[0].mean())


def _cma(dim: int, popsize: int, seed: int) -> Any:
    import cma

    rng = np.random.default_rng([seed, 3])
    options = {"popsize": popsize, "seed": seed + 1, "verbose": -9}
    options["randn"] = lambda *shape: rng.standard_normal(shape)
    return cma.CMAEvolutionStrategy(np.zeros(dim), SIGMA0, options)


def pycma_plain(task: Task, domain: Any, run: Episodes) -> np.ndarray:
    """One episode per candidate; pycma minimizes, so returns are negated."""
    es = _cma(linear_n_params(domain.n_inputs, domain.n_outputs), task.population, task.seed)
    try:
        while True:
            X = es.ask()
            es.tell(X, [-run(x) for x in X])
    except Spent:
        pass
    return es.result.xfavorite


def pycma_noise_handler(task: Task, domain: Any, run: Episodes) -> np.ndarray:
    """UH-CMA-ES as pycma's documentation runs it: ``NoiseHandler`` sets the evaluations
    per candidate and adapts the step size from re-evaluated rank changes."""
    import cma

    es = _cma(linear_n_params(domain.n_inputs, domain.n_outputs), task.population, task.seed)
    nh = cma.NoiseHandler(es.N, maxevals=[1, 1, 30])

    def f(x: np.ndarray) -> float:
        return -run(x)

    try:
        while True:
            X, fit = es.ask_and_eval(f, evaluations=nh.evaluations)
            es.tell(X, fit)
            es.sigma *= nh(X, fit, f, es.ask)
            es.countevals += nh.evaluations_just_done
    except Spent:
        pass
    return es.result.xfavorite


def nevergrad_tbpsa(task: Task, domain: Any, run: Episodes) -> np.ndarray:
    """nevergrad's TBPSA (population-size adaptation for noisy problems), one episode per
    ask, told the negated return."""
    import nevergrad as ng

    dim = linear_n_params(domain.n_inputs, domain.n_outputs)
    parametrization = ng.p.Array(init=np.zeros(dim)).set_mutation(sigma=SIGMA0)
    parametrization.random_state = np.random.RandomState(task.seed)
    optimizer = ng.optimizers.TBPSA(parametrization=parametrization, budget=task.episodes)
    try:
        while True:
            candidate = optimizer.ask()
            optimizer.tell(candidate, -run(candidate.value))
    except Spent:
        pass
    return np.asarray(optimizer.provide_recommendation().value)


def racing(task: Task, domain: Any, run: Episodes) -> np.ndarray:
    """Racing for CMA-ES selection after Heidrich-Meisner and Igel (ICML 2009).

    Every candidate gets one episode; then, round by round, the candidates whose
    membership of the mu selected ones is still open get one more, until it is decided
    for all or they reach ``t_limit`` episodes. A candidate is decided when its interval
    lies above the intervals of at least lambda - mu others (selected) or below those of
    at least mu others (discarded). ``t_limit`` grows by 1.5 when a race is not decided
    and shrinks by 1.5 when it is (their adaptation), within [3, 30]. The intervals are
    normal-theory 95% ones with the pooled deviation, in place of the paper's Hoeffding
    or Bernstein bounds, which need a known range of returns.
    """
    es = _cma(linear_n_params(domain.n_inputs, domain.n_outputs), task.population, task.seed)
    lam, mu = task.population, es.sp.weights.mu
    t_limit = 3.0
    z = stats.norm.ppf(0.975)
    try:
        while True:
            X = es.ask()
            sums = np.array([run(x) for x in X])
            squares = sums**2
            n = np.ones(lam)
            decided = np.zeros(lam, dtype=bool)
            while True:
                mean = sums / n
                dof = (n - 1).sum()
                pooled = math.sqrt(max(((squares - n * mean**2).sum()) / dof, 0.0)) if dof else 0
                half = z * pooled / np.sqrt(n) if dof else np.full(lam, np.inf)
                low, high = mean - half, mean + half
                above = (low[:, None] > high[None, :]).sum(axis=1)
                below = (high[:, None] < low[None, :]).sum(axis=1)
                decided = (above >= lam - mu) | (below >= mu)
                open_ = np.flatnonzero(~decided & (n < t_limit))
                if open_.size == 0:
                    break
                for i in open_:
                    r = run(X[i])
                    sums[i] += r
                    squares[i] += r * r
                    n[i] += 1
            t_limit = t_limit / 1.5 if decided.all() else t_limit * 1.5
            t_limit = min(max(t_limit, 3.0), 30.0)
            es.tell(X, list(-(sums / n)))
    except Spent:
        pass
    return es.result.xfavorite


PEERS: dict[str, Callable[[Task, Any, Episodes], np.ndarray]] = {
    "pycma-noise-handler": pycma_noise_handler,
    "pycma-plain": pycma_plain,
    "nevergrad-tbpsa": nevergrad_tbpsa,
    "racing": racing,
}


def execute(task: Task) -> Outcome:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    began = time.perf_counter()
    if task.method in PEERS:
        domain = get_domain(task.domain)
        run = Episodes(domain, task.seed, task.episodes)
        x = PEERS[task.method](task, domain, run)
        while run.left > 0:  # a peer that stopped early: its last point spends the rest
            run(x)
        online = float(np.mean(run.returns))
        champion = champion_score(domain, x, task.seed, task.champion_episodes)
        generations = -1
    else:
        online, champion, generations = evalloc_run(task)
    return Outcome(task, online, champion, generations, time.perf_counter() - began)


# ------------------------------------------------------------------------ statistics


def interval(values: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95% t-interval."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2:
        return float(values.mean()), math.nan
    half = stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / math.sqrt(values.size)
    return float(values.mean()), float(half)


def verdict(mean: float, half: float) -> str:
    if math.isnan(half):
        return "n/a"
    if mean - half > 0:
        return "ahead"
    if mean + half < 0:
        return "behind"
    return "level"


def run_all(
    tasks: list[Task], workers: int, cache: Path | None = None
) -> dict[tuple[str, str, int], Outcome]:
    """Every task's outcome; with ``cache``, outcomes found there (same task) are
    reused and new ones are appended as they finish (one JSON object a line)."""
    known: dict[Task, Outcome] = {}
    if cache is not None and cache.exists():
        for line in cache.read_text().splitlines():
            row = json.loads(line)
            task = Task(**row.pop("task"))
            known[task] = Outcome(task, **row)
    todo = [t for t in tasks if t not in known]
    outcomes = [known[t] for t in tasks if t in known]

    def keep(o: Outcome) -> None:
        outcomes.append(o)
        if cache is not None:
            row = {"task": asdict(o.task), "online": o.online, "champion": o.champion}
            row |= {"generations": o.generations, "seconds": o.seconds}
            with cache.open("a") as f:
                f.write(json.dumps(row) + "\n")

    if workers == 1:
        for t in todo:
            keep(execute(t))
    else:
        with ProcessPoolExecutor(workers) as pool:
            for o in pool.map(execute, todo, chunksize=1):
                keep(o)
    return {(o.task.method, o.task.domain, o.task.seed): o for o in outcomes}


def table(
    results: dict[tuple[str, str, int], Outcome],
    methods: list[str],
    domain: str,
    seeds: list[int],
    reference: str,
) -> str:
    """A markdown table: per method, the on-line reward and champion with 95% CIs, and
    the reference's paired difference against it (positive: the reference is ahead)."""
    rows = [
        f"{domain}, reference {reference} (differences: reference minus method)",
        "",
        "| method | generations | on-line reward | champion | ref - method, on-line | "
        "ref - method, champion | reference is |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    ref_online = np.array([results[reference, domain, s].online for s in seeds])
    ref_champion = np.array([results[reference, domain, s].champion for s in seeds])
    for method in methods:
        online = np.array([results[method, domain, s].online for s in seeds])
        champion = np.array([results[method, domain, s].champion for s in seeds])
        made = [results[method, domain, s].generations for s in seeds]
        gens = f"{np.mean(made):.0f}" if min(made) >= 0 else "-"
        o, oh = interval(online)
        c, ch = interval(champion)
        if method == reference:
            rows.append(f"| **{method}** | {gens} | {o:,.1f} ± {oh:,.1f} | {c:,.1f} ± {ch:,.1f} "
                        "| | | |")  # fmt: skip
            continue
        do, doh = interval(ref_online - online)
        dc, dch = interval(ref_champion - champion)
        rows.append(
            f"| {method} | {gens} | {o:,.1f} ± {oh:,.1f} | {c:,.1f} ± {ch:,.1f} | "
            f"{do:+,.1f} ± {doh:,.1f} | {dc:+,.1f} ± {dch:,.1f} | "
            f"{verdict(do, doh)} on-line, {verdict(dc, dch)} champion |"
        )
    return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------ parts


def part_cma(args: argparse.Namespace) -> None:
    sweep = [e for e in args.sweep if e <= args.episodes]
    fixed = [f"evalloc-fixed-{a}-{e}" for a in args.fixed_allocators for e in sweep]
    adaptive = [f"evalloc-adaptive-{a}" for a in args.allocators]
    peers = list(args.peers)
    size = {"episodes": args.episodes, "population": 20, "champion_episodes": 500}
    design = list(args.design_seeds)
    held_out = list(args.seeds)
    began = time.perf_counter()
    chosen = dict(args.chosen)
    if set(args.domains) - set(chosen):  # choose them on the design seeds
        design_tasks = [
            Task(m, d, s, **size) for s in design for d in args.domains for m in fixed + adaptive
        ]
        design_results = run_all(design_tasks, args.workers, args.cache)
    print(f"# CMA-ES, population 20, linear policy, {args.episodes:,} episodes per run")
    for domain in args.domains:
        if domain in chosen:
            best_adaptive, oracle = chosen[domain]
            print(f"{domain}: oracle fixed {oracle}, best adaptive {best_adaptive} (given)")
            continue

        def design_online(m: str, domain: str = domain) -> float:
            return float(np.mean([design_results[m, domain, s].online for s in design]))

        oracle = max(fixed, key=design_online)
        best_adaptive = max(adaptive, key=design_online)
        chosen[domain] = (best_adaptive, oracle)
        print(f"design seeds {design}, {domain}: oracle fixed = {oracle}; best adaptive = "
              f"{best_adaptive}")  # fmt: skip
        for m in adaptive + fixed:
            print(f"  {m}: {design_online(m):,.1f}")
    print()
    # On the held-out seeds: every adaptive allocator, the oracle fixed e, the peers.
    methods = {d: [chosen[d][0], chosen[d][1], *peers] for d in args.domains}
    for d in args.domains:
        methods[d] += [m for m in adaptive if m not in methods[d]]
    tasks = [Task(m, d, s, **size) for s in held_out for d in args.domains for m in methods[d]]
    results = run_all(tasks, args.workers, args.cache)
    print(f"held-out seeds {held_out}; {time.perf_counter() - began:.0f} s in all")
    print()
    for domain in args.domains:
        print(table(results, methods[domain], domain, held_out, chosen[domain][0]))


def part_neat(args: argparse.Namespace) -> None:
    size = {"episodes": args.episodes, "population": args.population or 100}
    size["champion_episodes"] = 1000
    methods = ["neat-adaptive", "neat-fixed"]
    seeds = list(args.seeds)
    tasks = [Task(m, d, s, **size) for s in seeds for d in args.domains for m in methods]
    began = time.perf_counter()
    results = run_all(tasks, args.workers, args.cache)
    print(f"# NEAT, population 100, {args.episodes:,} episodes per run, IE (alpha 20)")
    print(f"seeds {seeds}; {time.perf_counter() - began:.0f} s")
    print()
    for domain in args.domains:
        print(table(results, methods, domain, seeds, "neat-adaptive"))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("part", choices=("cma", "neat"))
    parser.add_argument("--seeds", type=int, default=10, help="held-out seeds (200, 201, ...)")
    parser.add_argument("--design-seeds", type=int, default=5, help="design seeds (100, ...)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per run")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--population", type=int, default=None, help="NEAT's (default 100)")
    parser.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=DOMAINS)
    parser.add_argument(
        "--chosen",
        nargs=3,
        action="append",
        default=[],
        metavar=("DOMAIN", "BEST_ADAPTIVE", "ORACLE_FIXED"),
        help="skip choosing on the design seeds for DOMAIN: the adaptive method and the "
        "fixed-e method already chosen there (repeatable)",
    )
    parser.add_argument(
        "--cache", type=Path, default=None, help="keep outcomes here (JSON lines) and reuse them"
    )
    parser.add_argument("--allocators", nargs="+", default=list(TUNING_FREE))
    parser.add_argument("--fixed-allocators", nargs="+", default=["ie", "thompson"])
    parser.add_argument("--peers", nargs="+", default=list(PEERS), choices=list(PEERS))
    parser.add_argument("--sweep", nargs="+", type=int, default=[20, 40, 100, 200, 400])
    args = parser.parse_args(argv)
    args.chosen = [(d, (a, f)) for d, a, f in args.chosen]
    args.seeds = range(200, 200 + args.seeds)
    args.design_seeds = range(100, 100 + args.design_seeds)
    if args.part == "cma":
        args.episodes = args.episodes or 16_000
        part_cma(args)
    else:
        args.episodes = args.episodes or 1_000_000
        part_neat(args)


if __name__ == "__main__":
    main()
