"""Where runs execute: in this process, in local worker processes, or on Ray.

Every backend takes the same :class:`~evalloc.experiments.config.RunConfig` objects
and runs each with :func:`~evalloc.experiments.execute.execute_run`, whose numbers
depend on the configuration alone; so the same grid gives the same numbers, bit for
bit, on every backend. Backends yield each :class:`RunResult` as it completes and the
driver writes it (:mod:`evalloc.experiments.storage`): workers never touch the results
folder, so a Ray cluster needs no shared file system, and a driver killed part-way
leaves nothing half-written under a run's final name.

- ``serial``: one run after the other in this process.
- ``processes``: a ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start
  method (fresh interpreters: safe with numba, torch and threads), one run per worker,
  all cores by default. Generation progress comes back through a multiprocessing queue.
  Workers exit on their own if the driver dies (even by SIGKILL).
- ``ray``: one Ray task per run (``num_cpus=1``), on the cluster at ``address`` when
  given (every node needs evalloc installed, the same version), else on a local Ray
  instance started for the grid and shut down after it. Only finished runs are
  reported.
"""

from __future__ import annotations

import multiprocessing
import os
import queue as queue_module
import signal
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, ClassVar

from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult, execute_run
from evalloc.experiments.progress import Progress


class RunFailedError(RuntimeError):
    """A run raised; the message names it, the original exception is the cause."""


def run_label(config: RunConfig) -> str:
    """How progress shows a run, e.g. ``mountain-car neat+softmax seed 3``."""
    return f"{config.domain} {config.searcher}+{config.allocator} seed {config.seed}"


def _failed(config: RunConfig, err: BaseException) -> RunFailedError:
    return RunFailedError(f"run {run_label(config)} ({config.folder_name}) failed: {err}")


class Backend(ABC):
    """Executes runs and yields their results as they complete (in any order)."""

    name: ClassVar[str]
    workers: int

    @abstractmethod
    def execute(self, configs: Sequence[RunConfig], progress: Progress) -> Iterator[RunResult]:
        """Run every configuration; yield each result when it is ready.

        Args:
            configs: the runs to execute.
            progress: told when runs start and how far their generations are.

        Raises:
            RunFailedError: when a run raises; the others are stopped.
        """


class SerialBackend(Backend):
    """One run after the other, in this process."""

    name = "serial"

    def __init__(self) -> None:
        self.workers = 1

    def execute(self, configs: Sequence[RunConfig], progress: Progress) -> Iterator[RunResult]:
        for config in configs:
            key = config.folder_name
            progress.run_started(key, run_label(config), config.generations)

            def on_generation(done: int, total: int, key: str = key) -> None:
                progress.generation(key, done, total)

            try:
                result = execute_run(config, on_generation)
            except Exception as err:
                raise _failed(config, err) from err
            yield result


# ------------------------------------------------------------------- local processes

_progress_queue: Any = None  # set in each worker by _init_worker


def _init_worker(progress_queue: Any, driver_pid: int) -> None:
    """Worker start-up: keep the progress queue, leave Ctrl-C to the driver, die with it."""
    global _progress_queue
    _progress_queue = progress_queue
    # Ctrl-C reaches the whole process group; the driver stops the pool itself, and
    # workers interrupted on their own would only print tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        # A SIGKILLed driver cannot stop its pool; without this, orphaned workers would
        # keep computing runs nobody collects, on cores a resumed grid needs.
        while True:
            time.sleep(1.0)
            if os.getppid() != driver_pid:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="evalloc-watchdog").start()


def _worker_run(config: RunConfig) -> RunResult:
    """Executed in a worker process: one run, with progress sent to the driver."""
    key = config.folder_name
    q = _progress_queue

    def on_generation(done: int, total: int) -> None:
        if q is not None:
            q.put(("generation", key, done, total))

    if q is not None:
        q.put(("started", key, config.generations))
    return execute_run(config, on_generation)


class ProcessBackend(Backend):
    """Runs spread over local worker processes.

    Args:
        workers: worker processes; all cores (``os.cpu_count()``) by default.
        start_method: a multiprocessing start method; ``spawn`` (default) or
            ``forkserver`` are safe with threads, ``fork`` is not offered.
    """

    name = "processes"

    def __init__(self, workers: int | None = None, start_method: str = "spawn") -> None:
        if workers is not None and (
            isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
        ):
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        if start_method not in ("spawn", "forkserver"):
            raise ValueError(f"start_method must be 'spawn' or 'forkserver', got {start_method!r}")
        self.workers = workers or os.cpu_count() or 1
        self.start_method = start_method

    def execute(self, configs: Sequence[RunConfig], progress: Progress) -> Iterator[RunResult]:
        if not configs:
            return
        context = multiprocessing.get_context(self.start_method)
        progress_queue = context.Queue()
        labels = {c.folder_name: run_label(c) for c in configs}
        finished: set[str] = set()

        def drain() -> None:
            while True:
                try:
                    message = progress_queue.get_nowait()
                except queue_module.Empty:
                    return
                kind, key = message[0], message[1]
                if key in finished:  # a late message of a run already collected
                    continue
                if kind == "started":
                    progress.run_started(key, labels[key], message[2])
                else:
                    progress.generation(key, message[2], message[3])

        pool = ProcessPoolExecutor(
            max_workers=min(self.workers, len(configs)),
            mp_context=context,
            initializer=_init_worker,
            initargs=(progress_queue, os.getpid()),
        )
        futures: dict[Future[RunResult], RunConfig] = {
            pool.submit(_worker_run, config): config for config in configs
        }
        pending = set(futures)
        clean = False
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                drain()
                for future in done:
                    config = futures[future]
                    try:
                        result = future.result()
                    except Exception as err:
                        raise _failed(config, err) from err
                    finished.add(config.folder_name)
                    yield result
            clean = True
        finally:
            if clean:
                pool.shutdown(wait=True)
            else:
                _stop_pool(pool)
            progress_queue.close()
            progress_queue.join_thread()


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel queued runs and end the running ones now (their results are unwanted)."""
    # The executor has no public way to stop running tasks; its process table is the
    # only handle on them (taken before shutdown, which may clear it).
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)


# ------------------------------------------------------------------------------- Ray


class RayBackend(Backend):
    """One Ray task per run.

    Args:
        address: a Ray cluster to connect to (``ray.init(address=...)``, e.g.
            ``"auto"`` or ``"ray://head:10001"``); without it a local instance with
            ``workers`` CPUs is started and shut down when the grid ends. An already
            initialized Ray (``ray.is_initialized()``) is used as it is.
        workers: CPUs of the local instance; all cores by default.

    Raises:
        ValueError: when Ray is not installed (the ``ray`` extra).
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ValueError("the ray backend needs Ray: pip install 'evalloc[ray]'") from None
        if workers is not None and (
            isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
        ):
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.address = address
        self.workers = workers or os.cpu_count() or 1

    def execute(self, configs: Sequence[RunConfig], progress: Progress) -> Iterator[RunResult]:
        import ray

        if not configs:
            return
        started_here = False
        refs: dict[Any, RunConfig] = {}
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, log_to_driver=False)
            else:
                ray.init(
                    num_cpus=self.workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=False,
                )
            started_here = True
        try:
            # Retries would rerun a failed run with the same numbers; report instead.
            remote = ray.remote(num_cpus=1, max_retries=0)(execute_run)
            refs.update({remote.remote(config): config for config in configs})
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
                for ref in ready:
                    config = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as err:
                        raise _failed(config, err) from err
                    yield result
        finally:
            for ref in refs:  # runs still queued or running when stopped early
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()


BACKENDS: dict[str, type[Backend]] = {
    "serial": SerialBackend,
    "processes": ProcessBackend,
    "ray": RayBackend,
}


def make_backend(name: str, workers: int | None = None, ray_address: str | None = None) -> Backend:
    """A backend by name.

    Args:
        name: ``serial``, ``processes`` or ``ray``.
        workers: processes or Ray CPUs (ignored by ``serial``); all cores by default.
        ray_address: the Ray cluster to connect to (``ray`` only).

    Raises:
        ValueError: for an unknown name, bad worker count, or Ray missing.
    """
    if name == "serial":
        return SerialBackend()
    if name == "processes":
        return ProcessBackend(workers)
    if name == "ray":
        return RayBackend(ray_address, workers)
    raise ValueError(f"unknown backend {name!r}; known: {', '.join(BACKENDS)}")
