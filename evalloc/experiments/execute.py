"""Run one :class:`~evalloc.experiments.config.RunConfig`: build its parts, run the loop.

This is the unit of work every backend ships to a worker. It returns a
:class:`RunResult` (plain arrays and JSON-ready rows, picklable for process pools and
Ray) and leaves writing it to the driver (:mod:`evalloc.experiments.storage`), so a
cluster needs no shared file system and only one process ever writes a results folder.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evalloc.experiments.config import RunConfig

# Network fields stored for the champion (evalloc.networks.Network), all numeric arrays.
NETWORK_ARRAYS = ("order", "conn_ptr", "sources", "weights", "bias", "activation", "outputs")


@dataclass
class RunResult:
    """What one run measured, ready to be written.

    Everything but the timing fields is a function of the configuration alone, the
    same on every machine and backend.
    """

    config: RunConfig
    returns: np.ndarray  # (N,), float64: every on-line episode's return, in order
    choices: np.ndarray  # (N,), int32: candidate index within its generation
    champion_returns: np.ndarray  # (champion_episodes,), float64
    generations: list[dict[str, Any]]  # one row per generation (no timing)
    champion: dict[str, np.ndarray] | None  # the champion Network's arrays, if a Network
    wall_seconds: float
    generation_wall_seconds: list[float] = field(default_factory=list)  # since the start

    @property
    def online_mean_return(self) -> float:
        """Mean return per episode over the whole run."""
        return float(self.returns.mean())

    @property
    def champion_mean_return(self) -> float | None:
        """The final champion's mean return over its further episodes (None if none)."""
        return float(self.champion_returns.mean()) if self.champion_returns.size else None


def build_parts(config: RunConfig) -> tuple[Any, Any, Any, Any, int]:
    """The domain, searcher, allocator and prior hook of a run, and the loop's seed.

    Args:
        config: the run.

    Returns:
        ``(domain, searcher, allocator, prior, loop_seed)``; ``prior`` is None without one.

    Raises:
        ValueError: for an unknown domain, searcher, allocator or prior name, parameters
            they reject, or a prior the searcher cannot feed (lineage: NEAT; kernel:
            parameter vectors).
    """
    from evalloc.allocators import make_allocator
    from evalloc.domains import get_domain
    from evalloc.searchers import make_searcher

    domain = get_domain(config.domain)
    searcher_rng, loop_seed = config.seeds()
    try:
        searcher = make_searcher(
            config.searcher,
            domain,
            config.population,
            searcher_rng,
            **dict(config.searcher_params),
        )
    except TypeError as err:  # an unexpected keyword: say so as a ValueError
        raise ValueError(f"searcher {config.searcher!r}: {err}") from None
    try:
        allocator = make_allocator(config.allocator, **dict(config.allocator_params))
    except TypeError as err:
        raise ValueError(f"allocator {config.allocator!r}: {err}") from None
    prior = build_prior(config)
    if prior is not None:
        prior.check_compatible(searcher)
    return domain, searcher, allocator, prior, loop_seed


def build_prior(config: RunConfig) -> Any:
    """The run's prior hook (a fresh one: hooks keep state across generations), or None."""
    if config.prior is None:
        return None
    from evalloc.priors import make_prior

    return make_prior(config.prior, **dict(config.prior_params))


def validate_configs(configs: Iterable[RunConfig]) -> None:
    """Check every configuration of a grid before any runs: what hours in would fail.

    For each distinct configuration: its sizes must fit in this machine's memory
    (:func:`check_memory`, before anything is built), its domain, searcher and
    allocator must build with their parameters (optional extras included), a prior
    must be one the searcher can feed (lineage: NEAT; kernel: parameter vectors), an
    allocator that evaluates every candidate once first must get at least one episode
    per candidate, and an adaptive budget's total and cap must each hold at least one
    generation's warm-up (one episode per candidate). Runs nothing.

    Raises:
        ValueError: naming the first configuration that cannot run, and why.
        MissingExtraError: (an ImportError) naming the extra to install.
    """
    seen: set[tuple[Any, ...]] = set()
    for config in configs:
        key = (
            config.domain,
            config.searcher,
            config.searcher_params,
            config.population,
            config.allocator,
            config.allocator_params,
            config.prior,
            config.prior_params,
            config.generations,
            config.episodes_per_generation,
            config.champion_episodes,
            config.budget,
            config.total_episodes,
        )
        if key in seen:
            continue
        seen.add(key)
        check_memory(config)
        _, searcher, allocator, _, _ = build_parts(config)
        n_candidates = len(searcher.ask())
        if config.budget == "adaptive":
            from evalloc.runtime.budget import AdaptiveBudget

            AdaptiveBudget(config.episodes, config.episodes_per_generation).check_population(
                n_candidates
            )
        if allocator.warms_up and config.episodes_per_generation < n_candidates:
            raise ValueError(
                f"allocator {config.allocator!r} evaluates every candidate once first, so "
                f"episodes_per_generation ({config.episodes_per_generation:,}) must be at "
                f"least the {n_candidates:,} candidates of a generation (--population); "
                f"raise --episodes-per-generation or lower --population"
            )


# A lower bound on what a candidate costs in memory (a NEAT genome of a 20-3 network
# takes about 6 kB, of a 16-16 one about 16 kB; measured with tracemalloc).
CANDIDATE_BYTES = 4096


def memory_needed(config: RunConfig) -> dict[str, int]:
    """A lower bound on the memory one run takes, by what takes it (bytes).

    Keys: ``"episode records"`` (returns and choices of every on-line episode),
    ``"a generation's episodes"`` (its draws and records), ``"champion episodes"``
    (their draws and returns), ``"the population"`` (candidates, and the Kalman
    allocator's covariance over them).
    """
    from evalloc.domains import get_domain

    domain = get_domain(config.domain)
    start_bytes = int(np.dtype(domain.start_dtype).itemsize * np.prod(domain.start_shape))
    k, e = config.population, config.episodes_per_generation
    population = k * CANDIDATE_BYTES
    if config.allocator == "kalman":
        population += 3 * 8 * k * k  # prior, posterior and gain-sized K x K arrays
    return {
        "episode records": 12 * config.episodes,
        "a generation's episodes": e * (start_bytes + 12),
        "champion episodes": config.champion_episodes * (start_bytes + 8),
        "the population": population,
    }


def available_memory() -> int | None:
    """Bytes of memory this process could still get (RAM available plus free swap), or
    None where it cannot be told."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            info = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in f if ":" in line}
        return info["MemAvailable"] + info.get("SwapFree", 0)
    except (OSError, KeyError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def check_memory(config: RunConfig) -> None:
    """Refuse a run whose sizes cannot fit in memory, before it builds or runs anything.

    Raises:
        ValueError: saying what needs the memory and which flag to lower.
    """
    needed = memory_needed(config)
    total = sum(needed.values())
    available = available_memory()
    if available is None or total <= available:
        return
    biggest = max(needed, key=needed.__getitem__)
    flags = {
        "episode records": "--generations x --episodes-per-generation",
        "a generation's episodes": "--episodes-per-generation",
        "champion episodes": "--champion-episodes",
        "the population": "--population",
    }
    raise ValueError(
        f"run {config.domain} {config.searcher}+{config.allocator} seed {config.seed} needs "
        f"at least {_gigabytes(total)} of memory ({biggest}: {_gigabytes(needed[biggest])}), "
        f"more than the {_gigabytes(available)} available; lower {flags[biggest]}"
    )


def _gigabytes(n: float) -> str:
    return f"{n / 1e9:,.1f} GB" if n >= 1e8 else f"{n / 1e6:,.1f} MB"


def execute_run(
    config: RunConfig,
    on_generation: Callable[[int, int], None] | None = None,
    episode_pool: str = "inline",
) -> RunResult:
    """Run one configuration through the on-line loop.

    Args:
        config: the run.
        on_generation: called as ``on_generation(done, total)`` after each generation
            (progress reporting).
        episode_pool: where the run's ``episode_workers`` run their episodes, one of
            ``evalloc.runtime.EPISODE_POOLS``: ``"inline"`` simulates them in this
            process; the others start real workers. The numbers are the same.

    Returns:
        The run's result.
    """
    from evalloc.core import checks
    from evalloc.runtime import EPISODE_POOLS, WorkerPool, run_online

    checks.one_of(episode_pool, "episode_pool", EPISODE_POOLS)
    began = time.perf_counter()
    domain, searcher, allocator, prior, loop_seed = build_parts(config)

    def callback(summary: Any) -> None:
        if on_generation is not None:
            on_generation(summary.generation + 1, config.max_generations)

    pool = None
    if episode_pool != "inline":
        pool = WorkerPool(domain, config.episode_workers, episode_pool)
    with single_threaded():
        try:
            record = run_online(
                searcher,
                allocator,
                domain,
                generations=config.generations,
                episodes_per_generation=config.episodes_per_generation,
                budget=config.budget,
                total_episodes=config.episodes,
                seed=loop_seed,
                champion_episodes=config.champion_episodes,
                callback=callback,
                prior=prior,
                episode_workers=config.episode_workers,
                pool=pool,
            )
        finally:
            if pool is not None:
                pool.close()
    rows = []
    for g in record.generations:
        row: dict[str, Any] = {
            "generation": int(g.generation),
            "mean_return": float(g.mean_return),
            "best_estimate": float(g.best_estimate),
            "best_index": int(g.best_index),
            "n_candidates": int(g.counts.shape[0]),
            "max_count": int(g.counts.max()),
            "episodes": g.episodes,  # e under the fixed budget; the rule's under adaptive
        }
        row.update({f"info_{k}": float(v) for k, v in sorted(g.info.items())})
        rows.append(row)
    return RunResult(
        config=config,
        returns=np.ascontiguousarray(record.returns, dtype=np.float64),
        choices=np.ascontiguousarray(record.choices, dtype=np.int32),
        champion_returns=np.ascontiguousarray(record.champion_returns, dtype=np.float64),
        generations=rows,
        champion=network_arrays(record.champion),
        wall_seconds=time.perf_counter() - began,
        generation_wall_seconds=[float(g.wall_seconds) for g in record.generations],
    )


@contextmanager
def single_threaded() -> Iterator[None]:
    """One thread for BLAS/OpenMP (via threadpoolctl, when installed) and torch.

    Parallelism is across runs, one per core; and a fixed thread count keeps reductions
    in the same order everywhere, so the numbers agree across backends (Ray's workers,
    say, default to one OpenMP thread while this process may use all cores).
    """
    limits = None
    try:
        from threadpoolctl import threadpool_limits

        limits = threadpool_limits(limits=1)
    except ImportError:
        pass
    torch = sys.modules.get("torch")
    torch_threads = torch.get_num_threads() if torch is not None else None
    if torch is not None:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if torch is not None and torch_threads is not None:
            torch.set_num_threads(torch_threads)
        if limits is not None:
            limits.restore_original_limits()


def network_arrays(policy: Any) -> dict[str, np.ndarray] | None:
    """The arrays of a :class:`~evalloc.networks.Network` (None for other policies)."""
    from evalloc.networks import Network

    if not isinstance(policy, Network):
        return None
    arrays = {name: np.asarray(getattr(policy, name)) for name in NETWORK_ARRAYS}
    arrays["n_inputs"] = np.asarray(policy.n_inputs, dtype=np.int64)
    return arrays
