"""evalloc's allocators against tuned policies of two bandit libraries, on the same tables.

Part ``bandits``: the three families of :mod:`evalloc.bandits` (default K = 100,
e = 10,000), common random numbers: every policy meets the same table of returns. The
peers are MABWiser 2.7 (Fidelity; UCB1, epsilon-greedy, softmax) and SMPyBandits 0.9.7
(Besson; UCB-alpha, MOSS, Thompson sampling and Bayes-UCB with Beta posteriors), given
each generation's returns rescaled to [0, 1] by the table's own minimum and maximum (a
range no allocator of evalloc is told). Each peer's parameter is tuned on generations
kept apart from the measurement (seeds 0 .. tune-seeds - 1; the measurement uses
1000 + s, as benchmarks/allocator_comparison.py), the lowest mean regret winning; the
best tuned policy of each library is then measured. evalloc's allocators run at their
defaults, one setting everywhere.

Printed per family: mean regret ± s.e., median regret, the paired difference of
``moderated-ie`` against each (a paired t-test and a Wilcoxon signed-rank test, the
share of generations where ``moderated-ie`` has less regret), and microseconds per pull
beside an ``np.argmax`` loop measured in the same run (a greedy rule, the floor of any
per-pull Python loop).

SMPyBandits 0.9.7 imports ``scipy.special.btdtri``, which SciPy 1.17 removed;
``betaincinv`` is the same function (the inverse of the regularized incomplete beta in
its third argument), so the name is patched in before the import.

Run:  python benchmarks/peers.py bandits [--seeds 30] [--tune-seeds 6] [--arms 100]
          [--budget 10000] [--libraries mabwiser,smpybandits] [--out FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import special, stats

from evalloc.allocators.interval_estimation import IntervalEstimation
from evalloc.allocators.moderated import ModeratedIntervalEstimation
from evalloc.allocators.moss import AdaUCB
from evalloc.allocators.thompson import ThompsonSampling
from evalloc.bandits import FAMILIES, Population, simulate

EVALLOC = {
    "evalloc ie(20) own": lambda: IntervalEstimation(alpha=20),
    "evalloc ie(20) pooled": lambda: IntervalEstimation(alpha=20, std_estimate="pooled"),
    "evalloc thompson": ThompsonSampling,
    "evalloc ada-ucb": AdaUCB,
    "evalloc moderated-ie": ModeratedIntervalEstimation,
}
REFERENCE = "evalloc moderated-ie"


class Peer:
    """One library policy behind ``choose() -> arm`` and ``update(arm, reward01)``."""

    def choose(self) -> int:
        raise NotImplementedError

    def update(self, arm: int, reward: float) -> None:
        raise NotImplementedError


class MABWiserPeer(Peer):
    """A MABWiser ``MAB`` with one learning policy: one pull of each arm, then ``fit``
    on them (MABWiser predicts only after a fit), then ``partial_fit`` per pull."""

    def __init__(self, policy: Any, n_arms: int, seed: int) -> None:
        from mabwiser.mab import MAB

        self.mab = MAB(list(range(n_arms)), policy, seed=seed)
        self.n_arms = n_arms
        self.first: list[tuple[int, float]] = []

    def choose(self) -> int:
        if len(self.first) < self.n_arms:
            return len(self.first)
        return int(self.mab.predict())

    def update(self, arm: int, reward: float) -> None:
        if len(self.first) < self.n_arms:
            self.first.append((arm, reward))
            if len(self.first) == self.n_arms:
                self.mab.fit([a for a, _ in self.first], [r for _, r in self.first])
            return
        self.mab.partial_fit([arm], [reward])


class SMPyPeer(Peer):
    """An SMPyBandits policy (``choice`` / ``getReward``)."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.policy.startGame()

    def choose(self) -> int:
        return int(self.policy.choice())

    def update(self, arm: int, reward: float) -> None:
        self.policy.getReward(arm, reward)


def smpybandits() -> Any:
    """``SMPyBandits.Policies``, with SciPy 1.17's missing ``btdtri`` patched in."""
    if not hasattr(special, "btdtri"):
        special.btdtri = special.betaincinv  # the same function under its old name
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its notices that numba and pykov are missing
        import SMPyBandits.Policies as policies
    return policies


PeerFactory = Callable[[Any, int, int], Peer]  # (parameter, n_arms, seed) -> Peer


def peer_grid() -> dict[str, tuple[str, PeerFactory, list[Any]]]:
    """``{name: (library, factory, parameter grid)}``; the grid is what tuning searches."""
    from mabwiser.mab import LearningPolicy

    P = smpybandits()
    return {
        "mabwiser ucb1": (
            "mabwiser",
            lambda a, k, s: MABWiserPeer(LearningPolicy.UCB1(alpha=a), k, s),
            [0.05, 0.1, 0.25, 0.5],
        ),
        "mabwiser epsilon-greedy": (
            "mabwiser",
            lambda a, k, s: MABWiserPeer(LearningPolicy.EpsilonGreedy(epsilon=a), k, s),
            [0.005, 0.01, 0.02, 0.05],
        ),
        "mabwiser softmax": (
            "mabwiser",
            lambda a, k, s: MABWiserPeer(LearningPolicy.Softmax(tau=a), k, s),
            [0.002, 0.005, 0.01, 0.02],
        ),
        "smpybandits ucb-alpha": (
            "smpybandits",
            lambda a, k, s: SMPyPeer(P.UCBalpha(k, alpha=a)),
            [0.01, 0.05, 0.2, 1.0],
        ),
        "smpybandits moss": ("smpybandits", lambda a, k, s: SMPyPeer(P.MOSS(k)), [None]),
        "smpybandits thompson": (
            "smpybandits",
            lambda a, k, s: SMPyPeer(P.Thompson(k)),
            [None],
        ),
        "smpybandits bayes-ucb": (
            "smpybandits",
            lambda a, k, s: SMPyPeer(P.BayesUCB(k)),
            [None],
        ),
    }


def run_peer(peer: Peer, pop: Population, budget: int) -> tuple[float, float]:
    """Regret of one generation and microseconds per pull."""
    table = pop.rewards
    lo, hi = float(table[:, :budget].min()), float(table[:, :budget].max())
    span = hi - lo if hi > lo else 1.0
    pulls = np.zeros(pop.n_arms, dtype=np.int64)
    t0 = time.perf_counter()
    for _ in range(budget):
        i = peer.choose()
        x = table.item(i, pulls.item(i))
        pulls[i] += 1
        peer.update(i, (x - lo) / span)
    us = (time.perf_counter() - t0) / budget * 1e6
    return float(pulls @ (pop.means.max() - pop.means)), us


def argmax_baseline(pop: Population, budget: int) -> float:
    """Microseconds per pull of a greedy loop: ``np.argmax`` over the means, one update."""
    table = pop.rewards
    pulls = np.zeros(pop.n_arms, dtype=np.int64)
    means = table[:, 0].copy()
    t0 = time.perf_counter()
    for _ in range(budget):
        i = int(np.argmax(means))
        j = pulls.item(i)
        pulls[i] = j + 1
        means[i] += (table.item(i, j) - means.item(i)) / (j + 1)
    return (time.perf_counter() - t0) / budget * 1e6


def bench_bandits(
    seeds: int, tune_seeds: int, n_arms: int, budget: int, libraries: list[str]
) -> dict[str, Any]:
    grid = {n: g for n, g in peer_grid().items() if g[0] in libraries} if libraries else {}
    for factory in EVALLOC.values():  # compile the kernels before anything is timed
        simulate(
            factory(),
            FAMILIES["gaussian"](np.random.default_rng(0), 4, 20),
            np.random.default_rng(0),
        )
    out: dict[str, Any] = {}
    for family, make in FAMILIES.items():

        def population(seed: int, make: Any = make) -> Population:
            return make(np.random.default_rng(seed), n_arms=n_arms, budget=budget)

        tuning = [population(s) for s in range(tune_seeds)]
        tuned: dict[str, tuple[Any, float]] = {}
        for name, (_, factory, values) in grid.items():
            scores = []
            for v in values:
                regrets = [
                    run_peer(factory(v, n_arms, s), p, budget)[0] for s, p in enumerate(tuning)
                ]
                scores.append(float(np.mean(regrets)))
            best = int(np.argmin(scores))
            tuned[name] = (values[best], scores[best])
        # The best tuned policy of each library, by its tuning regret.
        chosen: dict[str, str] = {}
        for name, (library, _, _) in grid.items():
            if library not in chosen or tuned[name][1] < tuned[chosen[library]][1]:
                chosen[library] = name
        rows: dict[str, dict[str, list[float]]] = {}
        for s in range(seeds):
            pop = population(1000 + s)
            for name, factory in EVALLOC.items():
                t0 = time.perf_counter()
                res = simulate(factory(), pop, np.random.default_rng(5000 + s), budget=budget)
                us = (time.perf_counter() - t0) / budget * 1e6
                rows.setdefault(name, {}).setdefault("regret", []).append(res.regret)
                rows[name].setdefault("us", []).append(us)
            for name in chosen.values():
                _, factory, _ = grid[name]
                regret, us = run_peer(factory(tuned[name][0], n_arms, 5000 + s), pop, budget)
                key = f"{name} ({tuned[name][0]})" if tuned[name][0] is not None else name
                rows.setdefault(key, {}).setdefault("regret", []).append(regret)
                rows[key].setdefault("us", []).append(us)
            rows.setdefault("np.argmax loop", {}).setdefault("us", []).append(
                argmax_baseline(pop, budget)
            )
        ref = np.array(rows[REFERENCE]["regret"])
        fam: dict[str, Any] = {"tuned": {n: list(v) for n, v in tuned.items()}}
        for name, r in rows.items():
            entry: dict[str, Any] = {"us_per_pull": float(np.median(r["us"]))}
            if "regret" in r:
                x = np.array(r["regret"])
                d = ref - x
                entry.update(
                    mean=float(x.mean()),
                    se=float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0,
                    median=float(np.median(x)),
                    n=int(x.size),
                    **paired_test(d),
                )
            fam[name] = entry
        out[family] = fam
    return out


def paired_test(d: np.ndarray) -> dict[str, float]:
    """``moderated-ie`` minus another, per generation: mean, s.e., two tests, wins."""
    n = d.size
    if n < 2 or not d.any():
        return {"diff": float(d.mean()), "diff_se": 0.0, "t_p": 1.0, "wilcoxon_p": 1.0,
                "ref_lower": float(np.mean(d < 0))}  # fmt: skip
    return {
        "diff": float(d.mean()),
        "diff_se": float(d.std(ddof=1) / np.sqrt(n)),
        "t_p": float(stats.ttest_1samp(d, 0.0).pvalue),
        "wilcoxon_p": float(stats.wilcoxon(d).pvalue),
        "ref_lower": float(np.mean(d < 0)),
    }


def print_bandits(out: dict[str, Any], n_arms: int, budget: int) -> None:
    for family, fam in out.items():
        print(f"\n### {family} (K = {n_arms}, e = {budget:,}; regret per generation)\n")
        tuned = ", ".join(f"{n} {v[0]}" for n, v in fam["tuned"].items())
        print(f"tuned on held-out generations: {tuned}\n")
        print(
            "| policy | n | mean regret ± se | median | moderated-ie - it: diff ± se "
            "| t-test p | Wilcoxon p | moderated-ie lower | us/pull |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for name, r in fam.items():
            if name == "tuned":
                continue
            if "mean" not in r:
                print(f"| {name} | | | | | | | | {r['us_per_pull']:.1f} |")
                continue
            print(
                f"| {name} | {r['n']} | {r['mean']:,.0f} ± {r['se']:,.0f} | {r['median']:,.0f} | "
                f"{r['diff']:+,.0f} ± {r['diff_se']:,.0f} | {r['t_p']:.2g} | "
                f"{r['wilcoxon_p']:.2g} | {r['ref_lower']:.2f} | {r['us_per_pull']:.1f} |"
            )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("part", choices=["bandits"])
    p.add_argument("--seeds", type=int, default=30, help="measured generations per family")
    p.add_argument("--tune-seeds", type=int, default=6, help="tuning generations per family")
    p.add_argument("--arms", type=int, default=100)
    p.add_argument("--budget", type=int, default=10_000)
    p.add_argument(
        "--libraries",
        default="mabwiser,smpybandits",
        help="peers from these (comma-separated; 'none' runs evalloc's allocators alone)",
    )
    p.add_argument("--out", help="write the results as JSON here")
    a = p.parse_args()
    libraries = [] if a.libraries == "none" else a.libraries.split(",")
    if not set(libraries) <= {"mabwiser", "smpybandits"}:
        p.error(f"--libraries must name mabwiser and/or smpybandits, got {a.libraries!r}")
    for name, value in (("--seeds", a.seeds), ("--tune-seeds", a.tune_seeds),
                        ("--arms", a.arms), ("--budget", a.budget)):  # fmt: skip
        if value < 1:
            p.error(f"{name} must be at least 1, got {value}")
    if a.budget < a.arms:
        p.error(f"--budget must be at least --arms (one pull each), got {a.budget} < {a.arms}")
    began = time.perf_counter()
    out = bench_bandits(a.seeds, a.tune_seeds, a.arms, a.budget, libraries)
    print_bandits(out, a.arms, a.budget)
    print(f"\n({time.perf_counter() - began:.0f} s)")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1, default=float)


if __name__ == "__main__":
    main()
