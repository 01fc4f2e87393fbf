"""Runs grouped into methods, per domain, with their curves ready for statistics.

A *method* is every run of one domain that shares a configuration but for the seed
(searcher, allocator, their parameters and the protocol's sizes). Its label is the
allocator's name, prefixed with the searcher when a domain holds several searchers,
and followed by the parameters or sizes only when needed to tell methods apart.

Curves are computed per run from its full episode record and then downsampled
(:func:`~evalloc.experiments.statistics.downsample`), so a grid of 25 million-episode
runs per method never needs more than one run's returns in memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from evalloc import paper
from evalloc.experiments.config import RunConfig
from evalloc.experiments.statistics import (
    cumulative_reward,
    downsample,
    moving_average,
    moving_average_episodes,
)
from evalloc.experiments.storage import StoredRun
from evalloc.searchers import SEARCHERS


@dataclass
class MethodRuns:
    """One method's runs in one domain.

    Attributes:
        domain, searcher, allocator: what the runs are.
        label: the method's name in tables and legends (unique within the domain).
        configs: the runs' configurations, by seed.
        online: (runs,) each run's mean return per episode.
        champion: (runs,) each run's final champion score (NaN where not scored).
        wall_seconds: (runs,) each run's wall time.
        moving_x: (P,) episode at which each moving-average point ends (1-based).
        moving: (runs, P) moving average over the last ``window`` episodes.
        cumulative_x: (P,) episode after which each cumulative point is taken.
        cumulative: (runs, P) cumulative reward.
        window: the moving average's window.
        code_commits: (runs,) the commit of the code that measured each run
            (``"unknown"`` for runs that did not record it).
        generations_made: (runs,) the generations each run made (its configuration's
            under the fixed budget; the adaptive budget's rule decides them).
    """

    domain: str
    searcher: str
    allocator: str
    label: str
    configs: list[RunConfig]
    online: np.ndarray
    champion: np.ndarray
    wall_seconds: np.ndarray
    moving_x: np.ndarray
    moving: np.ndarray
    cumulative_x: np.ndarray
    cumulative: np.ndarray
    window: int
    code_commits: tuple[str, ...] = ()
    generations_made: tuple[int, ...] = ()

    @property
    def n_runs(self) -> int:
        return len(self.configs)

    @property
    def protocol(self) -> str:
        """The sizes of the runs, e.g. ``pop 100, 100 gen x 10000 ep``."""
        c = self.configs[0]
        if c.budget == "adaptive":
            return (
                f"pop {c.population}, adaptive: {c.episodes} ep, "
                f"<= {c.episodes_per_generation} ep per gen"
            )
        return f"pop {c.population}, {c.generations} gen x {c.episodes_per_generation} ep"


def _method_key(config: RunConfig) -> tuple[Any, ...]:
    return (
        config.searcher,
        config.searcher_params,
        config.allocator,
        config.allocator_params,
        config.population,
        config.generations,
        config.episodes_per_generation,
        config.champion_episodes,
        config.budget,
        config.total_episodes,
    )


# The registry's order: the paper's searcher first, then the others.
SEARCHER_ORDER = tuple(SEARCHERS)


def _order(config: RunConfig) -> tuple[Any, ...]:
    searcher_rank = (
        SEARCHER_ORDER.index(config.searcher)
        if config.searcher in SEARCHER_ORDER
        else len(SEARCHER_ORDER)
    )
    rank = (
        paper.ALLOCATORS.index(config.allocator)
        if config.allocator in paper.ALLOCATORS
        else len(paper.ALLOCATORS)
    )
    return (searcher_rank, config.searcher, rank, config.allocator, str(config.allocator_params))


def _labels(keys: Sequence[tuple[Any, ...]]) -> list[str]:
    """Short unique labels: allocator, then what tells clashing methods apart (the
    allocator's parameters that differ, the sizes, the searcher's parameters)."""
    several_searchers = len({k[0] for k in keys}) > 1
    labels = [f"{k[0]}+{k[2]}" if several_searchers else str(k[2]) for k in keys]
    _tell_apart(labels, [dict(k[3]) for k in keys], "({})")
    # Methods of different sizes side by side: every label says its size (so that none
    # reads as the paper's method, nor stands beside the paper's numbers).
    mixed = len({k[4:] for k in keys}) > 1
    champions_differ = len({k[7:8] for k in keys}) > 1
    for i, k in enumerate(keys):
        if mixed or labels[i] in _clashing(labels):
            sizes = f"{k[5]}x{k[6]}" if k[8] == "fixed" else f"adaptive {k[9]}, <= {k[6]}"
            labels[i] += f" [{sizes}, pop {k[4]}" + (
                f", champion {k[7]}]" if champions_differ else "]"
            )
    _tell_apart(labels, [dict(k[1]) for k in keys], " {{{}}}")
    return labels


def _clashing(labels: list[str]) -> set[str]:
    return {x for x in labels if labels.count(x) > 1}


def _tell_apart(labels: list[str], params: list[dict[str, Any]], form: str) -> None:
    """Within each group of equal labels, append the parameters whose values differ
    between the group's methods (a parameter a method leaves at its default is not
    shown for it)."""
    groups: dict[str, list[int]] = {}
    for i, label in enumerate(labels):
        groups.setdefault(label, []).append(i)
    for members in groups.values():
        if len(members) < 2:
            continue
        names = sorted({n for i in members for n in params[i]})
        first = params[members[0]]
        # Compared by value: 20 and 20.0 are the same alpha.
        differing = [n for n in names if any(params[i].get(n) != first.get(n) for i in members)]
        for i in members:
            shown = [f"{n}={params[i][n]}" for n in differing if n in params[i]]
            if shown:
                labels[i] += form.format(",".join(shown))


def collect(
    runs: Sequence[StoredRun],
    window: int = paper.MOVING_AVERAGE_WINDOW,
    points: int = 1000,
    curves: bool = True,
) -> dict[str, list[MethodRuns]]:
    """Group verified runs into methods per domain and compute their curves.

    Args:
        runs: verified runs (e.g. from :func:`~evalloc.experiments.storage.find_runs`).
        window: the moving average's window (the paper: 1,000 episodes).
        points: points kept per curve.
        curves: compute the curves (False: only the per-run numbers of the summaries,
            without reading the episode records; the curve fields are then empty).

    Returns:
        ``{domain: [method, ...]}``, domains sorted, methods by searcher (neat, cma,
        es, then others) and allocator in the paper's order (uniform, egreedy,
        softmax, ie, then others).
    """
    by_domain: dict[str, dict[tuple[Any, ...], list[StoredRun]]] = {}
    for run in runs:
        by_domain.setdefault(run.config.domain, {}).setdefault(_method_key(run.config), []).append(
            run
        )
    out: dict[str, list[MethodRuns]] = {}
    for domain in sorted(by_domain):
        groups = by_domain[domain]
        keys = sorted(groups, key=lambda k: _order(groups[k][0].config))
        out[domain] = [
            _method(
                domain,
                label,
                sorted(groups[key], key=lambda r: r.config.seed),
                window,
                points if curves else 0,
            )
            for key, label in zip(keys, _labels(keys), strict=True)
        ]
    return out


def _method(domain: str, label: str, runs: list[StoredRun], window: int, points: int) -> MethodRuns:
    config = runs[0].config
    n = config.episodes
    moving_x_all = moving_average_episodes(n, window)
    moving_idx = downsample(moving_x_all.shape[0], points)
    cumulative_idx = downsample(n, points)
    moving, cumulative, online, champion, wall = [], [], [], [], []
    for run in runs:
        if points > 0:
            returns = run.returns()
            moving.append(moving_average(returns, window)[moving_idx])
            cumulative.append(cumulative_reward(returns)[cumulative_idx])
        else:
            moving.append(np.zeros(0))
            cumulative.append(np.zeros(0))
        online.append(run.summary["online_mean_return"])
        score = run.summary["champion_mean_return"]
        champion.append(np.nan if score is None else score)
        wall.append(run.summary.get("wall_seconds", np.nan))
    return MethodRuns(
        domain=domain,
        searcher=config.searcher,
        allocator=config.allocator,
        label=label,
        configs=[r.config for r in runs],
        online=np.array(online, dtype=np.float64),
        champion=np.array(champion, dtype=np.float64),
        wall_seconds=np.array(wall, dtype=np.float64),
        moving_x=moving_x_all[moving_idx],
        moving=np.array(moving),
        cumulative_x=cumulative_idx + 1,
        cumulative=np.array(cumulative),
        window=min(window, n),
        code_commits=tuple(str(r.summary.get("code_commit", "unknown")) for r in runs),
        generations_made=tuple(generations_made(r) for r in runs),
    )


def generations_made(run: StoredRun) -> int:
    """The generations a stored run made: its ``summary.json`` says so (runs written
    before budgets existed: their configuration's, all they could make)."""
    made = run.summary.get("generations")
    return int(made) if made is not None else int(run.config.max_generations)
