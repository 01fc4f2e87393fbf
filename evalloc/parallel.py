"""Parallel workers: an asynchronous driver over threads, local processes and Ray actors.

With k workers evaluating at once, an allocator no longer sees every return before its
next choice: up to k - 1 picks are *pending* (Section "pending picks" of
:mod:`evalloc.allocators.base`; every allocator says how they enter its rule). The
driver here is asynchronous: each worker, as soon as its episode ends, reports the
return, the allocator observes it (returns are observed in completion order) and
chooses that worker's next candidate. Workers hold the generation's compiled policies,
sent once per generation; per episode only ``(candidate, start)`` goes out and one
float comes back.

Backends:

- ``"simulated"``: no real workers. k picks are pending at all times and they
  complete in the order they were made (workers with equal episode times), so runs
  are bit-for-bit reproducible; the way to measure what parallelism costs an
  allocator (:func:`simulate_parallel` does this on a bandit population).
- ``"threads"``: a thread pool in this process (compiled kernels that release the GIL
  run in parallel; others interleave).
- ``"processes"``: local worker processes (``multiprocessing``, spawn), each holding
  the domain and the policies.
- ``"ray"``: Ray actors, one per worker, on a local or existing Ray cluster.

Randomness follows :func:`evalloc.loop.run_online`: the j-th episode dispatched in a
generation meets the j-th pre-drawn start, whichever candidate runs it, and with one
worker every backend gives exactly the sequential loop's numbers. With more workers
only ``"simulated"`` fixes the completion order; real backends observe returns in
whatever order episodes finish.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np

from evalloc.allocators.base import Estimates, EvaluationAllocator, Prior
from evalloc.loop import CHAMPION_EPISODES, RunRecord, run_online

BACKENDS = ("simulated", "threads", "processes", "ray")


@dataclass(frozen=True)
class AsyncResult:
    """One generation run by :func:`run_async`, in the order returns were observed.

    Attributes:
        returns: (budget,) float64, the returns in completion order.
        choices: (budget,) int64, the candidate of each.
        episodes: (budget,) int64, the dispatch index j of each (which start it met).
        workers: (budget,) int64, the worker that ran it.
        estimates: the allocator's estimates at the end.
        wall_seconds: time the generation took.
    """

    returns: np.ndarray
    choices: np.ndarray
    episodes: np.ndarray
    workers: np.ndarray
    estimates: Estimates
    wall_seconds: float


# ------------------------------------------------------------------- worker pools


class WorkerPool:
    """k workers that run episodes of one domain; reuse it across generations.

    ``load(policies)`` sends a generation's policies to every worker once;
    ``submit(w, j, i, start)`` asks worker ``w`` to run candidate ``i`` from start
    ``start`` (dispatch index ``j``); ``wait_any()`` blocks until some worker is done
    and returns ``(w, j, i, return)``. Use it as a context manager, or call
    :meth:`close`.

    Args:
        domain: has ``episode(policy, start) -> (return, length)``; for
            ``"processes"`` and ``"ray"`` it must be picklable.
        workers: k >= 1.
        backend: one of :data:`BACKENDS`.
        episode_fn: for ``"simulated"`` only: called as ``episode_fn(i, start)``
            instead of ``domain.episode(policies[i], start)`` (a bandit table, say).
    """

    def __init__(
        self,
        domain: Any,
        workers: int,
        backend: str = "processes",
        episode_fn: Callable[[int, Any], float] | None = None,
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1; got {workers!r}")
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
        self.domain = domain
        self.workers = int(workers)
        self.backend = backend
        self._impl = _make_backend(backend, domain, self.workers, episode_fn)

    def load(self, policies: Sequence[Any]) -> None:
        """Send a generation's policies to every worker."""
        self._impl.load(list(policies))

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        """Worker ``w`` runs candidate ``i`` on start ``start`` (dispatch index ``j``)."""
        self._impl.submit(w, j, i, start)

    def wait_any(self) -> tuple[int, int, int, float]:
        """``(worker, j, candidate, return)`` of the next episode to finish."""
        return self._impl.wait_any()

    def close(self) -> None:
        """Stop the workers."""
        self._impl.close()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Simulated:
    """k pending picks completing first-in first-out, run in this process."""

    def __init__(self, domain: Any, episode_fn: Callable[[int, Any], float] | None) -> None:
        self._domain = domain
        self._episode_fn = episode_fn
        self._policies: list[Any] = []
        self._queue: deque[tuple[int, int, int, Any]] = deque()

    def load(self, policies: list[Any]) -> None:
        self._policies = policies

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        self._queue.append((w, j, i, start))

    def wait_any(self) -> tuple[int, int, int, float]:
        w, j, i, start = self._queue.popleft()
        if self._episode_fn is not None:
            return w, j, i, float(self._episode_fn(i, start))
        return w, j, i, float(self._domain.episode(self._policies[i], start)[0])

    def close(self) -> None:
        self._queue.clear()


class _Threads:
    """One thread per worker, each with its own inbox; results on a shared queue."""

    def __init__(self, domain: Any, workers: int) -> None:
        self._domain = domain
        self._policies: list[Any] = []
        self._done: queue.Queue[tuple[int, int, int, float] | BaseException] = queue.Queue()
        self._inboxes: list[queue.Queue[tuple[int, int, Any] | None]] = [
            queue.Queue() for _ in range(workers)
        ]
        self._threads = [
            threading.Thread(target=self._work, args=(w,), daemon=True) for w in range(workers)
        ]
        for t in self._threads:
            t.start()

    def _work(self, w: int) -> None:
        inbox = self._inboxes[w]
        while True:
            job = inbox.get()
            if job is None:
                return
            j, i, start = job
            try:
                ret = float(self._domain.episode(self._policies[i], start)[0])
                self._done.put((w, j, i, ret))
            except BaseException as err:  # hand the error to the driver
                self._done.put(err)

    def load(self, policies: list[Any]) -> None:
        self._policies = policies  # shared memory: nothing to send

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        self._inboxes[w].put((j, i, start))

    def wait_any(self) -> tuple[int, int, int, float]:
        item = self._done.get()
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self) -> None:
        for inbox in self._inboxes:
            inbox.put(None)
        for t in self._threads:
            t.join(timeout=5)


def _process_worker(conn: Connection, domain: Any) -> None:
    """Body of a worker process: hold the policies, run episodes on request."""
    policies: list[Any] = []
    while True:
        msg = conn.recv()
        kind = msg[0]
        if kind == "run":
            _, j, i, start = msg
            try:
                conn.send((j, i, float(domain.episode(policies[i], start)[0])))
            except Exception as err:  # report, keep serving
                conn.send(("error", repr(err)))
        elif kind == "load":
            policies = msg[1]
        else:
            return


class _Processes:
    """Local worker processes connected by pipes (spawned: safe with threads)."""

    def __init__(self, domain: Any, workers: int) -> None:
        ctx = mp.get_context("spawn")
        self._conns: list[Connection] = []
        self._procs = []
        for _ in range(workers):
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_process_worker, args=(child, domain), daemon=True)
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        self._index = {id(c): w for w, c in enumerate(self._conns)}

    def load(self, policies: list[Any]) -> None:
        for c in self._conns:
            c.send(("load", policies))

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        self._conns[w].send(("run", j, i, start))

    def wait_any(self) -> tuple[int, int, int, float]:
        conn = wait(self._conns)[0]
        assert isinstance(conn, Connection)
        msg = conn.recv()
        if msg[0] == "error":
            raise RuntimeError(f"a worker process failed: {msg[1]}")
        j, i, ret = msg
        return self._index[id(conn)], j, i, ret

    def close(self) -> None:
        for c in self._conns:
            try:
                c.send(("stop",))
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()


class _EpisodeActor:
    """A Ray actor holding the domain and a generation's policies."""

    def __init__(self, domain: Any) -> None:
        self.domain = domain
        self.policies: list[Any] = []

    def load(self, policies: list[Any]) -> None:
        self.policies = policies

    def run(self, j: int, i: int, start: Any) -> tuple[int, int, float]:
        return j, i, float(self.domain.episode(self.policies[i], start)[0])


class _Ray:
    """One Ray actor per worker; ``ray.wait`` returns whichever finishes first."""

    def __init__(self, domain: Any, workers: int) -> None:
        import ray  # optional dependency: evalloc[ray]

        if not ray.is_initialized():
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        self._ray = ray
        actor = ray.remote(num_cpus=0)(_EpisodeActor)
        domain_ref = ray.put(domain)
        self._actors: list[Any] = [actor.remote(domain_ref) for _ in range(workers)]
        self._inflight: dict[Any, int] = {}

    def load(self, policies: list[Any]) -> None:
        ref = self._ray.put(policies)  # one copy in the object store for all actors
        self._ray.get([a.load.remote(ref) for a in self._actors])

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        self._inflight[self._actors[w].run.remote(j, i, start)] = w

    def wait_any(self) -> tuple[int, int, int, float]:
        done, _ = self._ray.wait(list(self._inflight), num_returns=1)
        w = self._inflight.pop(done[0])
        j, i, ret = self._ray.get(done[0])
        return w, j, i, ret

    def close(self) -> None:
        for a in self._actors:
            self._ray.kill(a)
        self._actors = []


def _make_backend(
    backend: str, domain: Any, workers: int, episode_fn: Callable[[int, Any], float] | None
) -> Any:
    if backend == "simulated":
        return _Simulated(domain, episode_fn)
    if episode_fn is not None:
        raise ValueError("episode_fn is only for the 'simulated' backend")
    if backend == "threads":
        return _Threads(domain, workers)
    if backend == "processes":
        return _Processes(domain, workers)
    return _Ray(domain, workers)


# ------------------------------------------------------------------------ drivers


def _drive(
    pool: WorkerPool,
    allocator: EvaluationAllocator,
    starts: Sequence[Any] | np.ndarray,
    budget: int,
    rng: np.random.Generator,
    what: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The asynchronous loop: keep every worker busy; observe in completion order."""
    returns = np.empty(budget)
    choices = np.empty(budget, dtype=np.int64)
    episodes = np.empty(budget, dtype=np.int64)
    worker_of = np.empty(budget, dtype=np.int64)
    select, observe = allocator.select, allocator.observe
    dispatched = 0
    for w in range(min(pool.workers, budget)):
        pool.submit(w, dispatched, select(rng), starts[dispatched])
        dispatched += 1
    for t in range(budget):
        w, j, i, ret = pool.wait_any()
        if not math.isfinite(ret):
            raise ValueError(
                f"episode {j} of {what} (candidate {i}) returned {ret}; returns must be "
                "finite numbers"
            )
        observe(i, ret)
        returns[t], choices[t], episodes[t], worker_of[t] = ret, i, j, w
        if dispatched < budget:
            pool.submit(w, dispatched, select(rng), starts[dispatched])
            dispatched += 1
    return returns, choices, episodes, worker_of


def run_async(
    policies: Sequence[Any],
    allocator: EvaluationAllocator,
    domain: Any,
    budget: int,
    workers: int,
    backend: str = "processes",
    rng: np.random.Generator | None = None,
    episode_rng: np.random.Generator | None = None,
    prior: Prior | None = None,
    pool: WorkerPool | None = None,
) -> AsyncResult:
    """One generation with ``workers`` episodes in flight at all times.

    Args:
        policies: the generation's policies (what ``domain.episode`` runs).
        allocator: any allocator; ``start`` is called here.
        domain: has ``draw_starts(rng, n)`` and ``episode(policy, start)``.
        budget: episodes this generation.
        workers: k >= 1 parallel workers.
        backend: one of :data:`BACKENDS` (ignored when ``pool`` is given).
        rng: the allocator's randomness (default: a fresh ``default_rng(0)``).
        episode_rng: draws the starts (default: a fresh ``default_rng(1)``).
        prior: passed to ``allocator.start``.
        pool: an open :class:`WorkerPool` to reuse (its policies are replaced).

    Returns:
        The generation's record, in completion order.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    episode_rng = np.random.default_rng(1) if episode_rng is None else episode_rng
    own = pool is None
    pool = WorkerPool(domain, workers, backend) if pool is None else pool
    try:
        began = time.perf_counter()
        allocator.start(len(policies), budget, prior=prior)
        pool.load(policies)
        starts = domain.draw_starts(episode_rng, budget)
        out = _drive(pool, allocator, starts, budget, rng, "the generation")
        return AsyncResult(*out, allocator.estimates(), time.perf_counter() - began)
    finally:
        if own:
            pool.close()


def run_online_async(
    searcher: Any,
    allocator: EvaluationAllocator,
    domain: Any,
    generations: int,
    episodes_per_generation: int,
    seed: int,
    workers: int,
    backend: str = "processes",
    champion_episodes: int = CHAMPION_EPISODES,
    prior: Callable[[Any, Estimates | None], Prior | None] | None = None,
) -> RunRecord:
    """:func:`evalloc.loop.run_online` with ``workers`` parallel workers.

    The seed is split as the sequential loop splits it, so with ``workers=1`` the
    record is identical to ``run_online``'s. ``returns`` and ``choices`` are in
    completion order within each generation. One pool serves all generations.

    Returns:
        The run record.
    """
    with WorkerPool(domain, workers, backend) as pool:

        def on_the_pool(
            policies: list[Any],
            allocator: EvaluationAllocator,
            starts: np.ndarray,
            rng: np.random.Generator,
            generation: int,
        ) -> tuple[np.ndarray, np.ndarray]:
            pool.load(policies)
            returns, choices, _, _ = _drive(
                pool, allocator, starts, len(starts), rng, f"generation {generation}"
            )
            return returns, choices

        record = run_online(
            searcher,
            allocator,
            domain,
            generations,
            episodes_per_generation,
            seed,
            champion_episodes=champion_episodes,
            prior=prior,
            run_generation=on_the_pool,
        )
    record.config.update(workers=workers, backend=backend)
    return record


def simulate_parallel(
    allocator: EvaluationAllocator,
    population: Any,
    rng: np.random.Generator,
    workers: int,
    budget: int | None = None,
) -> Any:
    """:func:`evalloc.bandits.simulate` with ``workers`` picks always pending.

    The simulated backend: picks complete first-in first-out, so with k workers every
    choice after the first k is made with k - 1 picks pending. The j-th pull of arm i
    returns ``population.rewards[i, j]`` as in the sequential simulation (common random
    numbers), and ``workers=1`` reproduces ``simulate`` exactly.

    Returns:
        An :class:`evalloc.bandits.SimulationResult`, returns in completion order.
    """
    from evalloc.bandits import SimulationResult

    e = population.max_pulls if budget is None else int(budget)
    table = population.rewards
    next_pull = np.zeros(population.n_arms, dtype=np.int64)

    def pull(i: int, start: Any) -> float:
        j = next_pull[i]
        next_pull[i] = j + 1
        return float(table[i, j])

    pool = WorkerPool(None, workers, "simulated", episode_fn=pull)
    allocator.start(population.n_arms, e)
    rewards, choices, _, _ = _drive(pool, allocator, [None] * e, e, rng, "the simulation")
    best = population.best_arm
    return SimulationResult(
        true_means=population.means,
        choices=choices,
        rewards=rewards,
        estimates=allocator.estimates(),
        best_reward=float(table[best, :e].sum()),
    )
