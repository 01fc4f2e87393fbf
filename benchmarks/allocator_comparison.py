"""Every allocator, the paper's four and those beyond it, on the same problems.

Parts (run one at a time; each prints a markdown table and can write JSON):

- ``bandits``: the three bandit families of :mod:`evalloc.bandits` at the paper's size
  (K = 100, e = 10,000), common random numbers, held-out seeds (1000 + s; the new
  allocators' defaults were chosen once on seeds 0-59). Cumulative reward with its
  standard error, the paired difference against interval estimation (alpha = 20) with
  a paired t-test and a Wilcoxon signed-rank test, the quality of the estimates handed
  to the searcher (Kendall's tau with the true means, top-10 shortfall), and the
  overhead per episode.
- ``parallel``: k = 8 and k = 64 simulated workers (k picks always pending, completed
  first-in first-out) against sequential selection, paired.
- ``prior``: a prior carried from the parents (here: the true mean plus Gaussian error
  of half the spread of the means, with that std) against none, paired; how many
  first episodes it skips.
- ``kalman``: the Kalman allocator's cost per episode at K = 100 for several batch
  sizes, and a correlated bandit (arm means a smooth function of a position) where
  an episode informs the neighbours.
- ``domains``: NEAT and CMA-ES on mountain car and job scheduling (reduced size, see
  the options), cumulative reward per run with 95% confidence intervals.

Run:  python benchmarks/allocator_comparison.py bandits [--seeds 200] [--out FILE]
      python benchmarks/allocator_comparison.py domains --runs 6 --population 50 ...
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import stats

from evalloc.allocators.base import EvaluationAllocator, Prior
from evalloc.allocators.epsilon_greedy import EpsilonGreedy
from evalloc.allocators.interval_estimation import IntervalEstimation
from evalloc.allocators.kalman import KalmanKnowledgeGradient
from evalloc.allocators.knowledge_gradient import KnowledgeGradient
from evalloc.allocators.moderated import ModeratedIntervalEstimation
from evalloc.allocators.moss import MOSS, AdaUCB
from evalloc.allocators.softmax import Softmax
from evalloc.allocators.thompson import ThompsonSampling
from evalloc.allocators.uniform import Uniform
from evalloc.bandits import FAMILIES, Population, simulate
from evalloc.core.kernels import kernel_correlation
from evalloc.core.records import CorrelatedPrior

# Softmax's tau per family, as in examples/01 (about a fifth of the spread of the means;
# the paper too tuned tau per domain).
TAU = {"gaussian": 20.0, "bimodal": 50.0, "heavy-tailed": 30.0}
PAPER_TAU = {"mountain-car": 50.0, "scheduling": 500.0}  # Whiteson and Stone, Section 5

Factory = Callable[[], EvaluationAllocator]


def paper_allocators(tau: float) -> dict[str, Factory]:
    return {
        "uniform": Uniform,
        "egreedy(0.25)": lambda: EpsilonGreedy(epsilon=0.25),
        f"softmax({tau:g})": lambda: Softmax(tau=tau),
        "ie(20)": lambda: IntervalEstimation(alpha=20),  # Algorithm 3's own deviation
        "ie(20,pooled)": lambda: IntervalEstimation(alpha=20, std_estimate="pooled"),
    }


def new_allocators(kalman: bool = True) -> dict[str, Factory]:
    out: dict[str, Factory] = {
        "moss": MOSS,
        "ada-ucb": AdaUCB,
        "kg": KnowledgeGradient,
        "thompson": ThompsonSampling,
        "moderated-ie": ModeratedIntervalEstimation,
    }
    if kalman:
        out["kalman"] = KalmanKnowledgeGradient
    return out


def paired(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Mean difference a - b, its standard error, paired t and Wilcoxon p-values."""
    d = np.asarray(a) - np.asarray(b)
    n = d.size
    se = float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    t_p = float(stats.ttest_rel(a, b).pvalue) if n > 1 and d.any() else 1.0
    t_p1 = float(stats.ttest_rel(a, b, alternative="greater").pvalue) if n > 1 and d.any() else 1.0
    w_p = float(stats.wilcoxon(d).pvalue) if n > 1 and d.any() else 1.0
    return {"diff": float(d.mean()), "se": se, "t_p": t_p, "t_p_greater": t_p1,
            "wilcoxon_p": w_p, "wins": float(np.mean(d > 0))}  # fmt: skip


def mean_se(x: Any) -> tuple[float, float]:
    x = np.asarray(x, dtype=np.float64)
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0


# ----------------------------------------------------------------------- bandits


def bench_bandits(seeds: int, kalman_seeds: int, only: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for family, make in FAMILIES.items():
        allocs = {**paper_allocators(TAU[family]), **new_allocators()}
        if only:
            allocs = {n: f for n, f in allocs.items() if n in only or n == "ie(20)"}
        rows: dict[str, dict[str, list[float]]] = {n: {} for n in allocs}
        for s in range(seeds):
            pop = make(np.random.default_rng(1000 + s))
            for name, factory in allocs.items():
                if name == "kalman" and s >= kalman_seeds:
                    continue
                t0 = time.perf_counter()
                res = simulate(factory(), pop, np.random.default_rng(5000 + s))
                dt = (time.perf_counter() - t0) / pop.max_pulls * 1e6
                r = rows[name]
                for key, value in (
                    ("reward", res.total_reward),
                    ("regret", res.regret),
                    ("kendall", res.kendall_tau),
                    ("top10", res.top_k_shortfall(10)),
                    ("us", dt),
                ):
                    r.setdefault(key, []).append(value)
        ie = np.array(rows["ie(20)"]["reward"])
        fam: dict[str, Any] = {}
        for name, r in rows.items():
            n = len(r["reward"])
            fam[name] = {
                "n": n,
                "reward": mean_se(r["reward"]),
                "regret": mean_se(r["regret"]),
                "kendall": mean_se(r["kendall"]),
                "top10": mean_se(r["top10"]),
                "us_per_episode": float(np.median(r["us"])),
                "vs_ie": paired(np.array(r["reward"]), ie[:n]),
            }
        out[family] = fam
    return out


def print_bandits(out: dict[str, Any]) -> None:
    for family, fam in out.items():
        print(f"\n### {family} (K = 100, e = 10,000)\n")
        print(
            "| allocator | n | cumulative reward | vs IE(20): diff ± se | t-test p | one-sided p "
            "| Wilcoxon p | wins | Kendall tau | top-10 shortfall | us/episode |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for name, r in fam.items():
            v = r["vs_ie"]
            print(
                f"| {name} | {r['n']} | {r['reward'][0]:,.0f} ± {r['reward'][1]:,.0f} | "
                f"{v['diff']:+,.0f} ± {v['se']:,.0f} | {v['t_p']:.2g} | {v['t_p_greater']:.2g} | "
                f"{v['wilcoxon_p']:.2g} | {v['wins']:.2f} | {r['kendall'][0]:.3f} | "
                f"{r['top10'][0]:.1f} | {r['us_per_episode']:.1f} |"
            )


# ---------------------------------------------------------------------- parallel


def bench_parallel(seeds: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    allocs = {"ie(20)": lambda: IntervalEstimation(alpha=20), **new_allocators(kalman=False)}
    for family, make in FAMILIES.items():
        fam: dict[str, Any] = {}
        for name, factory in allocs.items():
            seq, par = [], {8: [], 64: []}
            uni = []
            for s in range(seeds):
                pop = make(np.random.default_rng(1000 + s))
                seq.append(simulate(factory(), pop, np.random.default_rng(5000 + s)).total_reward)
                for k in par:
                    res = simulate(factory(), pop, np.random.default_rng(5000 + s), workers=k)
                    par[k].append(res.total_reward)
                uni.append(simulate(Uniform(), pop, np.random.default_rng(0)).total_reward)
            gain = float(np.mean(seq) - np.mean(uni))
            fam[name] = {
                "sequential": mean_se(seq),
                "gain_over_uniform": gain,
                **{
                    f"k{k}": {**paired(np.array(seq), np.array(v)), "share_of_gain": 0.0}
                    for k, v in par.items()
                },
            }
            for k in par:
                fam[name][f"k{k}"]["share_of_gain"] = fam[name][f"k{k}"]["diff"] / gain
        out[family] = fam
    return out


def print_parallel(out: dict[str, Any]) -> None:
    print("\n### Loss of cumulative reward with k parallel workers (sequential - parallel)\n")
    print("| family | allocator | sequential reward | k = 8 loss ± se (% of gain) | "
          "k = 64 loss ± se (% of gain) |")  # fmt: skip
    print("|---|---|---|---|---|")
    for family, fam in out.items():
        for name, r in fam.items():
            k8, k64 = r["k8"], r["k64"]
            print(
                f"| {family} | {name} | {r['sequential'][0]:,.0f} | "
                f"{k8['diff']:,.0f} ± {k8['se']:,.0f} ({100 * k8['share_of_gain']:.2f}%) | "
                f"{k64['diff']:,.0f} ± {k64['se']:,.0f} ({100 * k64['share_of_gain']:.2f}%) |"
            )


# ------------------------------------------------------------------------- prior


def inherited_prior(pop: Population, rng: np.random.Generator) -> Prior:
    """A calibrated prior: the true means plus error of half their spread."""
    s = 0.5 * float(np.std(pop.means))
    return Prior(mean=pop.means + s * rng.standard_normal(pop.n_arms), std=np.full(pop.n_arms, s))


def bench_prior(seeds: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    allocs = new_allocators(kalman=False)
    for family, make in FAMILIES.items():
        fam: dict[str, Any] = {}
        for name, factory in allocs.items():
            plain, informed, skipped = [], [], []
            for s in range(seeds):
                pop = make(np.random.default_rng(1000 + s))
                prior = inherited_prior(pop, np.random.default_rng(9000 + s))
                plain.append(simulate(factory(), pop, np.random.default_rng(5000 + s)).total_reward)
                alloc = factory()
                res = _simulate_with_prior(alloc, pop, prior, np.random.default_rng(5000 + s))
                informed.append(res["reward"])
                skipped.append(res["skipped"])
            fam[name] = {**paired(np.array(informed), np.array(plain)),
                         "skipped_first_episodes": float(np.mean(skipped))}  # fmt: skip
        out[family] = fam
    return out


def _simulate_with_prior(
    alloc: EvaluationAllocator, pop: Population, prior: Prior, rng: np.random.Generator
) -> dict[str, float]:
    e = pop.max_pulls
    alloc.start(pop.n_arms, e, prior=prior)
    pulls = np.zeros(pop.n_arms, dtype=np.int64)
    total = 0.0
    for _ in range(e):
        i = alloc.select(rng)
        x = float(pop.rewards[i, pulls[i]])
        pulls[i] += 1
        alloc.observe(i, x)
        total += x
    return {"reward": total, "skipped": float(pop.n_arms - len(alloc._warm))}


def print_prior(out: dict[str, Any]) -> None:
    print("\n### Prior from the parents vs none (paired; reward gain per generation)\n")
    print("| family | allocator | gain ± se | t-test p | skipped first episodes |")
    print("|---|---|---|---|---|")
    for family, fam in out.items():
        for name, r in fam.items():
            print(
                f"| {family} | {name} | {r['diff']:+,.0f} ± {r['se']:,.0f} | {r['t_p']:.2g} | "
                f"{r['skipped_first_episodes']:.1f} |"
            )


# ------------------------------------------------------------------------ kalman


def correlated_population(rng: np.random.Generator, k: int = 100, e: int = 10_000):
    """Arms at positions on [0, 1]; means a smooth random function (GP, length 0.1)."""
    x = np.sort(rng.random(k))
    d = np.abs(x[:, None] - x[None, :])
    corr = kernel_correlation(d, "squared_exponential", lengthscale=0.1)
    chol = np.linalg.cholesky(corr + 1e-9 * np.eye(k))
    means = -500.0 + 100.0 * chol @ rng.standard_normal(k)
    stds = np.full(k, 150.0)
    rewards = means[:, None] + stds[:, None] * rng.standard_normal((k, e))
    return Population("correlated", means, stds, rewards), corr


def bench_kalman(seeds: int) -> dict[str, Any]:
    out: dict[str, Any] = {"cost_us_per_episode": {}}
    pop = FAMILIES["gaussian"](np.random.default_rng(0))
    for every in (1, 10, 100):
        alloc = KalmanKnowledgeGradient(update_every=every)
        e = 3000 if every == 1 else 10_000
        t0 = time.perf_counter()
        simulate(alloc, pop, np.random.default_rng(1), budget=e)
        out["cost_us_per_episode"][every] = (time.perf_counter() - t0) / e * 1e6
    t0 = time.perf_counter()
    simulate(IntervalEstimation(), pop, np.random.default_rng(1))
    out["cost_us_per_episode"]["ie(20), same loop"] = (time.perf_counter() - t0) / 1e4 * 1e6
    rows: dict[str, list[float]] = {}
    for s in range(seeds):
        pop, corr = correlated_population(np.random.default_rng(2000 + s))
        k = pop.n_arms
        # What a searcher knows: the correlation; not the means (known=False).
        cp = CorrelatedPrior(mean=np.zeros(k), std=np.ones(k), corr=corr, known=np.zeros(k, bool))
        runs = {
            "ie(20)": (IntervalEstimation(), None),
            "thompson": (ThompsonSampling(), None),
            "kalman, independent": (KalmanKnowledgeGradient(), None),
            "kalman, kernel prior": (KalmanKnowledgeGradient(), cp),
        }
        for name, (alloc, prior) in runs.items():
            if prior is None:
                r = simulate(alloc, pop, np.random.default_rng(5000 + s)).total_reward
            else:
                r = _simulate_with_prior(alloc, pop, prior, np.random.default_rng(5000 + s))[
                    "reward"
                ]
            rows.setdefault(name, []).append(r)
    ie = np.array(rows["ie(20)"])
    out["correlated"] = {
        n: {"reward": mean_se(v), "vs_ie": paired(np.array(v), ie)} for n, v in rows.items()
    }
    return out


def print_kalman(out: dict[str, Any]) -> None:
    print("\n### Kalman allocator: cost per select + observe at K = 100\n")
    print("| update_every | us/episode |")
    print("|---|---|")
    for k, v in out["cost_us_per_episode"].items():
        print(f"| {k} | {v:,.1f} |")
    print("\n### Correlated bandit (means smooth in a position; kernel prior known)\n")
    print("| allocator | cumulative reward | vs IE(20) ± se | t-test p |")
    print("|---|---|---|---|")
    for name, r in out["correlated"].items():
        v = r["vs_ie"]
        print(
            f"| {name} | {r['reward'][0]:,.0f} ± {r['reward'][1]:,.0f} | "
            f"{v['diff']:+,.0f} ± {v['se']:,.0f} | {v['t_p']:.2g} |"
        )


# ----------------------------------------------------------------------- domains


def bench_domains(
    runs: int, population: int, episodes: int, generations: int, searchers: list[str]
) -> dict[str, Any]:
    from evalloc.domains import get_domain
    from evalloc.priors import KernelRegressionPrior, LineagePrior
    from evalloc.runtime import run_online
    from evalloc.searchers import make_searcher

    out: dict[str, Any] = {}
    for domain_name in ("mountain-car", "scheduling"):
        domain = get_domain(domain_name)
        for searcher_name in searchers:
            tau = PAPER_TAU[domain_name]
            allocs: dict[str, tuple[Factory, Any]] = {
                f"softmax({tau:g}) [paper, tuned]": (lambda t=tau: Softmax(tau=t), None),
                "ie(20) [paper]": (lambda: IntervalEstimation(alpha=20), None),
                "thompson": (ThompsonSampling, None),
                "ada-ucb": (AdaUCB, None),
            }
            if searcher_name == "neat":
                allocs["thompson + lineage prior"] = (ThompsonSampling, LineagePrior)
            else:
                allocs["thompson + kernel prior"] = (ThompsonSampling, KernelRegressionPrior)
            key = f"{domain_name} / {searcher_name}"
            res: dict[str, Any] = {}
            for name, (factory, hook) in allocs.items():
                totals, champs, secs = [], [], []
                for r in range(runs):
                    searcher = make_searcher(
                        searcher_name, domain, population=population,
                        rng=np.random.default_rng(r),
                    )  # fmt: skip
                    t0 = time.perf_counter()
                    rec = run_online(
                        searcher,
                        factory(),
                        domain,
                        generations=generations,
                        episodes_per_generation=episodes,
                        seed=r,
                        champion_episodes=200,
                        prior=hook() if hook is not None else None,
                    )
                    secs.append(time.perf_counter() - t0)
                    totals.append(float(rec.returns.sum()))
                    champs.append(rec.champion_mean_return)
                res[name] = {"total": totals, "champion": champs, "seconds": secs}
                print(f"{key}: {name} done ({np.mean(secs):.0f} s/run)", flush=True)
            out[key] = res
    return out


def print_domains(out: dict[str, Any]) -> None:
    for key, res in out.items():
        print(f"\n### {key}\n")
        print("| allocator | cumulative reward (mean, 95% CI) | paired diff vs best paper "
              "method (95% CI) | champion |")  # fmt: skip
        print("|---|---|---|---|")
        paper = [n for n in res if "[paper" in n]
        best = max(paper, key=lambda n: np.mean(res[n]["total"]))
        for name, r in res.items():
            t = np.array(r["total"])
            half = stats.t.ppf(0.975, t.size - 1) * t.std(ddof=1) / np.sqrt(t.size)
            d = t - np.array(res[best]["total"])
            dh = stats.t.ppf(0.975, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size)
            print(
                f"| {name} | {t.mean():,.0f} [{t.mean() - half:,.0f}, {t.mean() + half:,.0f}] | "
                f"{d.mean():+,.0f} [{d.mean() - dh:+,.0f}, {d.mean() + dh:+,.0f}] vs {best} | "
                f"{np.mean(r['champion']):,.1f} |"
            )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("part", choices=["bandits", "parallel", "prior", "kalman", "domains"])
    p.add_argument("--seeds", type=int, default=30)
    p.add_argument("--kalman-seeds", type=int, default=20)
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--population", type=int, default=50)
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--generations", type=int, default=10)
    p.add_argument("--searchers", default="neat,cma")
    p.add_argument("--allocators", help="bandits: only these (comma-separated) and ie(20)")
    p.add_argument("--out", help="write the results as JSON here")
    a = p.parse_args()
    try:  # one BLAS thread: on a shared 2-core machine more only oversubscribe
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
    began = time.perf_counter()
    if a.part == "bandits":
        # Commas inside parentheses belong to a name: "thompson,ie(20,pooled)".
        only = re.findall(r"[^,(]+(?:\([^)]*\))?", a.allocators) if a.allocators else None
        out = bench_bandits(a.seeds, a.kalman_seeds, only)
        print_bandits(out)
    elif a.part == "parallel":
        out = bench_parallel(a.seeds)
        print_parallel(out)
    elif a.part == "prior":
        out = bench_prior(a.seeds)
        print_prior(out)
    elif a.part == "kalman":
        out = bench_kalman(a.seeds)
        print_kalman(out)
    else:
        out = bench_domains(a.runs, a.population, a.episodes, a.generations, a.searchers.split(","))
        print_domains(out)
    print(f"\n({time.perf_counter() - began:.0f} s)")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(out, f, indent=1, default=float)


if __name__ == "__main__":
    main()
