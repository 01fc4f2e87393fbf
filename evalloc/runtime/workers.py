"""Episode workers: k episodes of one generation at a time, on threads, processes or Ray.

With k workers an allocator no longer sees every return before its next choice: up to
k picks are *pending* (see :mod:`evalloc.allocators.base`; every allocator says how they
enter its rule). A :class:`WorkerPool` is an
:class:`~evalloc.runtime.episodes.EpisodeRunner` for
:func:`~evalloc.runtime.episodes.run_episodes`: the driver dispatches k picks, then
observes returns in dispatch order, each followed by one new pick. Workers hold the
generation's policies, sent once per generation (:meth:`WorkerPool.load`); per episode
only ``(candidate, start)`` goes out and one float comes back.

Kinds (:data:`POOLS`):

- ``"threads"``: a thread pool in this process (compiled kernels run in parallel
  where they release the GIL; others interleave);
- ``"processes"``: local worker processes (``multiprocessing``, spawn), each holding
  the domain and the policies;
- ``"ray"``: Ray actors, one per worker, on a local or existing Ray cluster.

Because returns are observed in dispatch order, a run gives the same numbers on every
kind of pool and with :class:`~evalloc.runtime.episodes.InlineEpisodes` of the same k
(the in-process simulation of k workers): only the wall time differs. A worker that
finishes early waits for the oldest episode in flight, which costs little when episodes
take similar time.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import signal
import sys
import threading
from collections.abc import Sequence
from multiprocessing.connection import Connection, wait
from typing import Any

from evalloc.core import checks

POOLS = ("threads", "processes", "ray")

#: The most workers a pool of each kind starts. Threads and processes are this
#: machine's (a process holds the domain and an interpreter, ~100 MB; the OS runs out
#: of threads near a few thousand); Ray's actors may spread over a cluster. Checked
#: before any worker starts, so that a typo in --episode-workers is one line, not a
#: machine brought to its knees.
MAX_WORKERS = {"threads": 256, "processes": 256, "ray": 4096}


def check_workers(workers: int, kind: str) -> int:
    """``workers`` if a pool of ``kind`` may start that many, else a ``ValueError``."""
    kind = checks.one_of(kind, "kind", POOLS)
    n = checks.integer(workers, "workers", low=1)
    if n > MAX_WORKERS[kind]:
        raise ValueError(
            f"--episode-workers {n:,} with --episode-pool {kind} would start {n:,} "
            f"{'Ray actors' if kind == 'ray' else kind}; at most {MAX_WORKERS[kind]:,} "
            "(the inline pool simulates any number in this process)"
        )
    return n


#: Every way to run a generation's episodes: in this process, or on a pool.
EPISODE_POOLS = ("inline", *POOLS)

# Spawned worker processes start by importing the main script again (as __mp_main__).
MAIN_GUARD_HINT = (
    "a script that starts local worker processes (a grid on the processes backend, "
    'episode workers on processes) must do so under `if __name__ == "__main__":`, '
    "because every worker process imports the script again"
)


class EpisodeWorkerLost(RuntimeError):
    """An episode worker (a process or a Ray actor) died: killed, out of memory, or it
    never started. Its generation's picks in flight are lost, so the run fails."""


def exit_text(code: int | None) -> str:
    """A dead process's exit code in words: "killed by SIGKILL", "exit status 1"."""
    if code is None:
        return "exit status unknown"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def main_is_a_script() -> bool:
    """Whether the main module is a user's script file (not evalloc's command line)."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    return bool(getattr(main, "__file__", None)) and not (spec and spec.name.startswith("evalloc"))


class WorkerPool:
    """k workers that run episodes of one domain; reuse it across generations.

    ``load(policies)`` sends a generation's policies to every worker once;
    ``submit(j, i, start)`` runs candidate ``i`` from ``start`` as episode ``j`` on a
    free worker; ``result(j)`` blocks until episode ``j`` is done and returns its return.
    Use it as a context manager, or call :meth:`close`.

    Args:
        domain: has ``episode(policy, start) -> (return, length)``; for
            ``"processes"`` and ``"ray"`` it must be picklable.
        workers: k >= 1.
        kind: one of :data:`POOLS`.
        ray_address: for ``"ray"``, a running cluster's address (``None``: a local one).
    """

    def __init__(
        self, domain: Any, workers: int, kind: str = "processes", ray_address: str | None = None
    ) -> None:
        self.workers = check_workers(workers, kind)
        self.kind = kind
        self.domain = domain
        self._impl = _POOL_KINDS[kind](domain, self.workers, ray_address)
        self._free = list(range(self.workers))
        self._worker_of: dict[int, int] = {}
        self._done: dict[int, float] = {}

    def load(self, policies: Sequence[Any]) -> None:
        """Send a generation's policies to every worker."""
        self._impl.load(list(policies))

    def submit(self, j: int, i: int, start: Any) -> None:
        """Run candidate ``i`` from ``start`` as episode ``j`` on a free worker."""
        if not self._free:
            raise RuntimeError(
                f"all {self.workers} workers are busy; collect a result() before submitting"
            )
        w = self._free.pop()
        self._worker_of[j] = w
        self._impl.submit(w, j, i, start)

    def result(self, j: int) -> float:
        """The return of episode ``j``, waiting for it (others that finish are kept)."""
        if j not in self._worker_of:
            raise ValueError(f"episode {j} was not submitted (or its result was collected)")
        while j not in self._done:
            finished, ret = self._impl.wait_any()
            self._done[finished] = ret
        self._free.append(self._worker_of.pop(j))
        return self._done.pop(j)

    def close(self) -> None:
        """Stop the workers."""
        self._impl.close()

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Threads:
    """One thread per worker, each with its own inbox; results on a shared queue."""

    def __init__(self, domain: Any, workers: int, ray_address: str | None) -> None:
        self._domain = domain
        self._policies: list[Any] = []
        self._done: queue.Queue[tuple[int, float] | BaseException] = queue.Queue()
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
                self._done.put((j, float(self._domain.episode(self._policies[i], start)[0])))
            except BaseException as err:  # hand the error to the driver
                self._done.put(err)

    def load(self, policies: list[Any]) -> None:
        self._policies = policies  # shared memory: nothing to send

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        self._inboxes[w].put((j, i, start))

    def wait_any(self) -> tuple[int, float]:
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
                conn.send((j, float(domain.episode(policies[i], start)[0])))
            except Exception as err:  # report, keep serving
                conn.send(("error", repr(err)))
        elif kind == "load":
            policies = msg[1]
        else:
            return


class _Processes:
    """Local worker processes connected by pipes (spawned: safe with threads)."""

    def __init__(self, domain: Any, workers: int, ray_address: str | None) -> None:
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

    def load(self, policies: list[Any]) -> None:
        for w, c in enumerate(self._conns):
            try:
                c.send(("load", policies))
            except OSError:  # BrokenPipeError, ConnectionResetError: the worker is gone
                raise self._lost(w) from None

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        try:
            self._conns[w].send(("run", j, i, start))
        except OSError:
            raise self._lost(w) from None

    def wait_any(self) -> tuple[int, float]:
        conn = wait(self._conns)[0]
        assert isinstance(conn, Connection)
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            raise self._lost(self._conns.index(conn)) from None
        if msg[0] == "error":
            raise RuntimeError(f"a worker process failed: {msg[1]}")
        return msg

    def _lost(self, w: int) -> EpisodeWorkerLost:
        """The error for worker ``w`` gone (killed, out of memory, or it never started)."""
        process = self._procs[w]
        process.join(timeout=1.0)
        code = process.exitcode
        how = "its pipe closed" if code is None else exit_text(code)  # None: still alive
        hint = f"; {MAIN_GUARD_HINT}" if code == 1 and main_is_a_script() else ""
        return EpisodeWorkerLost(
            f"episode worker process {w + 1} of {len(self._procs)} died ({how}); its "
            f"generation cannot finish{hint}"
        )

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

    def run(self, j: int, i: int, start: Any) -> tuple[int, float]:
        return j, float(self.domain.episode(self.policies[i], start)[0])


class _Ray:
    """One Ray actor per worker; ``ray.wait`` returns whichever finishes first."""

    def __init__(self, domain: Any, workers: int, ray_address: str | None) -> None:
        import ray  # optional dependency: evalloc[ray]

        if not ray.is_initialized():
            if ray_address is None:
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=ray_address, log_to_driver=False)
        self._ray = ray
        actor = ray.remote(num_cpus=0)(_EpisodeActor)
        domain_ref = ray.put(domain)
        self._actors: list[Any] = [actor.remote(domain_ref) for _ in range(workers)]
        self._inflight: set[Any] = set()

    def load(self, policies: list[Any]) -> None:
        ref = self._ray.put(policies)  # one copy in the object store for all actors
        try:
            self._ray.get([a.load.remote(ref) for a in self._actors])
        except self._ray.exceptions.RayActorError as err:
            raise self._lost(err) from None

    def submit(self, w: int, j: int, i: int, start: Any) -> None:
        self._inflight.add(self._actors[w].run.remote(j, i, start))

    def wait_any(self) -> tuple[int, float]:
        done, _ = self._ray.wait(list(self._inflight), num_returns=1)
        self._inflight.discard(done[0])
        try:
            result: tuple[int, float] = self._ray.get(done[0])
        except self._ray.exceptions.RayActorError as err:
            raise self._lost(err) from None
        return result

    def _lost(self, err: Exception) -> EpisodeWorkerLost:
        why = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        return EpisodeWorkerLost(
            f"an episode worker (Ray actor) of {len(self._actors)} died ({why[:160]}); "
            "its generation cannot finish"
        )

    def close(self) -> None:
        for a in self._actors:
            self._ray.kill(a)
        self._actors = []


_POOL_KINDS: dict[str, Any] = {"threads": _Threads, "processes": _Processes, "ray": _Ray}
