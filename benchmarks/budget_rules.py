"""Corrections of the adaptive budget's rule that were tried and dropped, measured again.

docs/design.md, "When a generation ends", derives the rule on main
(:meth:`evalloc.runtime.budget.AdaptiveBudget.should_end_generation`) and reports these
tries. Each variant here is a subclass of :class:`AdaptiveBudget` that changes only
when a generation ends; the script puts it in the place of ``AdaptiveBudget`` for its own
runs (``make_budget`` builds the run's budget from that name) and runs CMA-ES (population
20, linear policy, 16,000 episodes, KG, cap 400: the configuration of
benchmarks/peers_search.py) on the *design* seeds, paired against the rule on main.

- ``regressed``: a generation's gain ``d`` predicted at this generation's reliability
  ``r``, from the regression of each generation's realized gain on the reliability its
  selection was made at (the gain of a generation depends on its length).
- ``marginal-value``: non-myopic, Charnov's marginal value theorem: end when one more
  round adds less than the generation's average so far, a generation's value being its
  reward above the mean child plus its gain (regressed on ``r``) enjoyed by every
  episode left.
- ``no-tie-breeding``: when nothing tells the candidates apart (spread 0), keep
  evaluating instead of breeding.
- ``carry-spread``: a zero moment estimate of the children's spread is replaced by the
  last generation's positive one, as the noise carries over.
- ``geometric``: non-myopic, breeding now advances the rest of the run by a
  generation, worth the improvement still to come (the drift decaying geometrically
  at the ratio of the later half's drift to the earlier half's), not only ``d``.

Run:  python benchmarks/budget_rules.py [--seeds 100-119] [--variants ...] [--workers 2]
      python benchmarks/budget_rules.py --caps 200 400 800 --variants main
      python benchmarks/budget_rules.py --variants main --fixed kg-200 thompson-40
      python benchmarks/budget_rules.py --episodes 800 --seeds 1-1 --workers 1
          (a smoke size; tests/test_benchmarks.py runs one)
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor
from typing import Any
from unittest import mock

import numpy as np
from scipy import stats

import evalloc.runtime.budget as budget_module
from evalloc.allocators.base import EvaluationAllocator
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import execute_run

DOMAINS = ("mountain-car", "scheduling")
MAIN = budget_module.AdaptiveBudget


class _Measured(MAIN):
    """The rule on main, also keeping per generation the reliability its selection was
    made at and its children's spread (the variants read them)."""

    def __init__(self, total_episodes: int, cap: int) -> None:
        super().__init__(total_episodes, cap)
        self._reliabilities: list[float] = []
        self._last_spread = 0.0

    def _state(self, allocator: EvaluationAllocator) -> dict[str, Any] | None:
        """The rule's quantities now (None when it cannot be asked yet)."""
        stats_ = allocator.stats
        evaluated = stats_.count > 0
        sigma = stats_.pooled_std()
        if math.isnan(sigma):
            sigma = self._noise
        if evaluated.sum() < 2 or math.isnan(sigma):
            return None
        counts = stats_.count[evaluated].astype(np.float64)
        means = stats_.mean[evaluated]
        centre, spread = self._child_distribution(means, counts, sigma)
        weight = spread**2 / (spread**2 + sigma**2 / counts) if spread > 0 else 0 * counts
        lead = float(np.max(weight * (means - centre)))
        length, k = self._in_generation, self._n
        identified = spread / math.sqrt(spread**2 + sigma**2 * k / length) if spread else 0.0
        reliability = (
            spread / math.sqrt(spread**2 + sigma**2 * float(np.mean(1.0 / counts)))
            if spread
            else 0.0
        )
        return {
            "sigma": sigma,
            "centre": centre,
            "spread": spread,
            "lead": lead,
            "cost": lead * (1.0 - identified * (length - k) / length),
            "r": reliability,
            "counts": counts,
            "means": means,
        }

    def end_generation(self, allocator: EvaluationAllocator) -> None:
        state = self._state(allocator)
        ended = len(self._means)
        super().end_generation(allocator)
        if len(self._means) > ended:
            self._reliabilities.append(state["r"] if state else math.nan)
            if state and state["spread"] > 0:
                self._last_spread = state["spread"]

    def _regression(self) -> tuple[float, float, float] | None:
        """(mean gain, mean r, slope >= 0) of each generation's gain on its reliability,
        over the later half (None before two gains are known)."""
        gains = np.diff(np.array(self._means))
        r = np.array(self._reliabilities[: len(gains)])
        first = len(gains) // 2 if len(gains) >= 8 else 0
        gains, r = gains[first:], r[first:]
        known = ~np.isnan(r)
        gains, r = gains[known], r[known]
        if len(gains) < 2:
            return None
        spread = float(r.var())
        slope = (
            float(((r - r.mean()) * (gains - gains.mean())).mean() / spread) if spread > 1e-6 else 0
        )
        # A more reliable selection does not lower the expected gain: the slope is >= 0.
        return float(gains.mean()), float(r.mean()), max(slope, 0.0)


class Regressed(_Measured):
    """``d`` predicted at this generation's reliability, from the regression of each
    generation's gain on the reliability its selection was made at."""

    def should_end_generation(self, allocator: EvaluationAllocator) -> bool:
        state, fit = self._state(allocator), self._regression()
        if state is None:
            return False
        if fit is None:
            return True
        gain, mean_r, slope = fit
        return state["cost"] <= gain + slope * (state["r"] - mean_r)


class MarginalValue(_Measured):
    """End when one more round adds less value than the generation's average so far
    (Charnov's marginal value theorem), counting its gain for every episode left."""

    def should_end_generation(self, allocator: EvaluationAllocator) -> bool:
        state, fit = self._state(allocator), self._regression()
        if state is None:
            return False
        if fit is None:
            return True
        gain, mean_r, slope = fit
        sigma, spread, k, length = state["sigma"], state["spread"], self._n, self._in_generation

        def reliability(n: int) -> float:
            return spread / math.sqrt(spread**2 + sigma**2 * k / n) if spread > 0 else 0.0

        future = max(self.remaining - length, 0)  # episodes that enjoy this generation's gain
        above = float((state["counts"] * (state["means"] - state["centre"])).sum())
        value = above + (gain + slope * (reliability(length) - mean_r)) * future
        round_value = k * state["lead"] * reliability(length) + slope * future * (
            reliability(length + k) - reliability(length)
        )
        return round_value <= k * value / length


class NoTieBreeding(_Measured):
    """Keep evaluating while nothing tells the candidates apart (spread estimate 0)."""

    def should_end_generation(self, allocator: EvaluationAllocator) -> bool:
        state = self._state(allocator)
        if state is None or state["spread"] <= 0:
            return False
        return super().should_end_generation(allocator)


class CarrySpread(_Measured):
    """A zero moment estimate of the children's spread replaced by the last positive one."""

    def _child_distribution(
        self, means: np.ndarray, counts: np.ndarray, sigma: float
    ) -> tuple[float, float]:
        centre, spread = super()._child_distribution(means, counts, sigma)
        return centre, spread if spread > 0 else self._last_spread


class Geometric(_Measured):
    """The cost of breeding compared with the improvement still to come over the run."""

    def should_end_generation(self, allocator: EvaluationAllocator) -> bool:
        state = self._state(allocator)
        if state is None:
            return False
        later = self._drift()
        if later is None:
            return True
        return state["cost"] <= self._to_come(later, self.remaining / self._in_generation)

    def _to_come(self, later: float, generations_left: float) -> float:
        means, n = self._means, len(self._means)
        if n < 4 or later <= 0:
            return later
        half = n // 2
        earlier = (means[half] - means[0]) / half
        if earlier <= 0:
            return later
        ratio = min((later / earlier) ** (1.0 / max(n - 1 - half, 1)), 1.0)
        g = max(generations_left, 1.0)
        return later * g if ratio >= 1.0 else later * (1.0 - ratio**g) / (1.0 - ratio)


VARIANTS: dict[str, type[budget_module.AdaptiveBudget]] = {
    "main": MAIN,
    "regressed": Regressed,
    "marginal-value": MarginalValue,
    "no-tie-breeding": NoTieBreeding,
    "carry-spread": CarrySpread,
    "geometric": Geometric,
}


def run(task: tuple[str, int, str, int, int]) -> tuple[float, float, int, np.ndarray]:
    """(on-line reward, champion, generations, each episode's return) of one CMA-ES run
    under a variant, or of the fixed budget (``fixed-<allocator>``, ``e`` given as the
    cap)."""
    variant, cap, domain, seed, episodes = task
    fixed = variant.startswith("fixed-")
    config = RunConfig(
        domain=domain,
        searcher="cma",
        allocator=variant.removeprefix("fixed-") if fixed else "kg",
        seed=seed,
        population=20,
        champion_episodes=500,
        episodes_per_generation=min(cap, episodes),
        total_episodes=episodes,
        **({} if fixed else {"budget": "adaptive"}),
    )
    # make_budget builds the class the module names: the variant, for this run only.
    with mock.patch.object(budget_module, "AdaptiveBudget", VARIANTS.get(variant, MAIN)):
        result = execute_run(config)
    champion = float(result.champion_returns.mean())
    return result.online_mean_return, champion, len(result.generations), result.returns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", default="100-119", help="design seeds, FIRST-LAST")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--caps", nargs="+", type=int, default=[400])
    parser.add_argument(
        "--fixed",
        nargs="*",
        default=[],
        metavar="ALLOCATOR-E",
        help="fixed budgets to list too, e.g. kg-200 thompson-40 (the oracles)",
    )
    parser.add_argument("--episodes", type=int, default=16_000)
    parser.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=DOMAINS)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--blocks", type=int, default=0, help="also the on-line reward per block of N episodes"
    )
    args = parser.parse_args()
    first, _, last = args.seeds.partition("-")
    seeds = list(range(int(first), int(last or first) + 1))
    methods = [("main", 400)] + [
        (v, c) for v in args.variants for c in args.caps if (v, c) != ("main", 400)
    ]
    for spec in args.fixed:
        allocator, _, e = spec.rpartition("-")
        methods.append((f"fixed-{allocator}", int(e)))
    tasks = [(v, c, d, s, args.episodes) for v, c in methods for d in args.domains for s in seeds]
    with ProcessPoolExecutor(args.workers) as pool:
        outcomes = dict(zip(tasks, pool.map(run, tasks), strict=True))
    print(f"CMA-ES, KG, {args.episodes:,} episodes, seeds {seeds[0]}-{seeds[-1]}; paired")
    print("differences against the rule on main (cap 400), 95% t-intervals over seeds\n")
    print("| domain | rule | cap or e | generations | on-line | champion | - main, on-line |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for domain in args.domains:
        base = np.array([outcomes[("main", 400, domain, s, args.episodes)][0] for s in seeds])
        for v, c in methods:
            rows = np.array([outcomes[(v, c, domain, s, args.episodes)][:3] for s in seeds])
            diff = rows[:, 0] - base
            half = (
                stats.t.ppf(0.975, len(seeds) - 1) * diff.std(ddof=1) / math.sqrt(len(seeds))
                if len(seeds) > 1
                else math.nan
            )
            shown = f"{diff.mean():+.1f}" + ("" if math.isnan(half) else f" ± {half:.1f}")
            if (v, c) == ("main", 400):
                shown = ""
            print(
                f"| {domain} | {v} | {c} | {rows[:, 2].mean():.1f} | {rows[:, 0].mean():,.1f} "
                f"| {rows[:, 1].mean():,.1f} | {shown} |"
            )

    if args.blocks:
        print(f"\nOn-line reward per block of {args.blocks:,} episodes (mean over seeds)\n")
        for domain in args.domains:
            for v, c in methods:
                runs = [outcomes[(v, c, domain, s, args.episodes)][3] for s in seeds]
                blocks = [r[: len(r) // args.blocks * args.blocks] for r in runs]
                means = np.mean([b.reshape(-1, args.blocks).mean(axis=1) for b in blocks], axis=0)
                print(f"{domain} {v} {c}: " + " ".join(f"{m:,.1f}" for m in means))


if __name__ == "__main__":
    main()
