"""Where runs execute: in this process, in local worker processes, or on Ray.

Every backend takes the same :class:`~evalloc.experiments.config.RunConfig` objects
and runs each with :func:`~evalloc.experiments.execute.execute_run`, whose numbers
depend on the configuration alone; so the same grid gives the same numbers, bit for
bit, on every backend. Backends yield each :class:`RunResult` as it completes and the
driver writes it (:mod:`evalloc.experiments.storage`): workers never touch the results
folder, so a Ray cluster needs no shared file system, and a driver killed part-way
leaves no run that passes for finished (``summary.json`` is written last).

- ``serial``: one run after the other in this process.
- ``processes``: a ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start
  method (fresh interpreters: safe with numba, torch and threads), one run per worker,
  all cores by default. Generation progress comes back through a multiprocessing queue.
  Workers exit on their own if the driver dies (even by SIGKILL).
- ``ray``: one Ray task per run (``num_cpus=1``), on the cluster at ``address`` when
  given (every node needs evalloc installed, the same version), else on a local Ray
  instance started for the grid and shut down after it. Only finished runs are
  reported. Connecting to a cluster gives up after ``connect_timeout`` seconds.

A lost worker does not stop the grid: runs depend on their configuration alone, so a
run whose worker process died (killed, out of memory) is started again and gives the
same bytes. The loss is reported through ``progress.note``; a run that loses its
worker :data:`MAX_ATTEMPTS` times fails the grid with :class:`RunFailedError`. A run
that raises is never retried: it would raise again.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import queue as queue_module
import signal
import socket
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, ClassVar

from evalloc.core import checks
from evalloc.core.extras import require
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult, execute_run
from evalloc.experiments.progress import Progress
from evalloc.runtime.workers import MAIN_GUARD_HINT, exit_text, main_is_a_script

MAX_ATTEMPTS = 3  # starts of one run whose worker keeps dying before the grid gives up
DEFAULT_CONNECT_TIMEOUT = 30.0  # seconds to wait for a Ray cluster (--ray-timeout)


class RunFailedError(RuntimeError):
    """A run raised; the message names it, the original exception is the cause."""


def run_label(config: RunConfig) -> str:
    """How progress shows a run, e.g. ``mountain-car neat+softmax seed 3``."""
    return f"{config.domain} {config.searcher}+{config.allocator} seed {config.seed}"


def _failed(config: RunConfig, err: BaseException) -> RunFailedError:
    return RunFailedError(f"run {run_label(config)} ({config.folder_name}) failed: {err}")


def refuse_a_reimported_main() -> None:
    """Stop a worker process that is importing the user's script again from starting
    a grid of its own (which would otherwise fail on the results folder's lock, with a
    message that blames another process).

    Raises:
        RuntimeError: inside a spawned worker's import of an unguarded main script.
    """
    # multiprocessing marks a starting worker as "inheriting" while it imports the main
    # script (runpy, as __mp_main__); its own check for this case reads the same flag.
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        script = getattr(sys.modules.get("__mp_main__"), "__file__", "the main script")
        raise RuntimeError(
            f"this worker process is running the top level of {script} again: {MAIN_GUARD_HINT}"
        )


def _hint_for_the_main_script() -> str:
    """The main-guard hint, when the driver is a user's script (not evalloc's CLI)."""
    return f" ({MAIN_GUARD_HINT})" if main_is_a_script() else ""


def interrupt_behind(err: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C (or SIGTERM, as :class:`~evalloc.cli.Terminated`) that caused ``err``,
    if one did. A signal handler's exception raised while numba's compiled code calls back
    into Python (to unpickle a constant, to build an exception) comes out as a
    SystemError chained to it; that is a stop, not a failed run."""
    seen: set[int] = set()
    cause: BaseException | None = err
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, KeyboardInterrupt):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return None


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
    """One run after the other, in this process.

    Args:
        episode_pool: where each run's episode workers run (``"inline"``: simulated in
            this process; ``"threads"``, ``"processes"``, ``"ray"``: a real pool,
            for a single long run). The numbers are the same either way.
    """

    name = "serial"

    def __init__(self, episode_pool: str = "inline") -> None:
        from evalloc.runtime import EPISODE_POOLS

        self.workers = 1
        self.episode_pool = checks.one_of(episode_pool, "episode_pool", EPISODE_POOLS)

    def execute(self, configs: Sequence[RunConfig], progress: Progress) -> Iterator[RunResult]:
        for config in configs:
            key = config.folder_name
            progress.run_started(key, run_label(config), config.max_generations)

            def on_generation(done: int, total: int, key: str = key) -> None:
                progress.generation(key, done, total)

            try:
                result = execute_run(config, on_generation, self.episode_pool)
            except Exception as err:
                interrupt = interrupt_behind(err)
                if interrupt is not None:
                    raise interrupt from None
                raise _failed(config, err) from err
            yield result


# ------------------------------------------------------------------- local processes

_progress_queue: Any = None  # set in each worker by _init_worker

#: An environment variable naming a file. When it is set, every worker process appends
#: one JSON line there per event, as it happens: ``{"event": "started" | "generation",
#: "run": folder name, "pid": the worker's pid, "done": generations done}``. A monitor
#: or a test waits on these (a run started, a worker busy with a run) instead of on the
#: clock. Unset (the default), nothing is written.
EVENTS_ENV = "EVALLOC_WORKER_EVENTS"


def _announce(event: str, key: str, pid: int, done: int) -> None:
    """Append one event line to the :data:`EVENTS_ENV` file, if one is named."""
    path = os.environ.get(EVENTS_ENV)
    if path:
        line = json.dumps({"event": event, "run": key, "pid": pid, "done": done})
        with open(path, "a", encoding="utf-8") as f:  # one short append: one write
            f.write(line + "\n")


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


def _worker_run(config: RunConfig) -> tuple[int, RunResult]:
    """Executed in a worker process: one run, with progress sent to the driver.

    Returns the worker's pid with the result, so the driver knows which worker is free;
    the ``started`` message tells it which run a worker holds, should the worker die.
    """
    key = config.folder_name
    q = _progress_queue
    pid = os.getpid()

    def on_generation(done: int, total: int) -> None:
        if q is not None:
            q.put(("generation", key, done, total))
        _announce("generation", key, pid, done)

    if q is not None:
        q.put(("started", key, config.max_generations, pid))
    _announce("started", key, pid, 0)
    return pid, execute_run(config, on_generation)


class ProcessBackend(Backend):
    """Runs spread over local worker processes.

    Args:
        workers: worker processes; all cores (``os.cpu_count()``) by default.
        start_method: a multiprocessing start method; ``spawn`` (default) or
            ``forkserver`` are safe with threads, ``fork`` is not offered.
    """

    name = "processes"

    def __init__(self, workers: int | None = None, start_method: str = "spawn") -> None:
        if workers is not None:
            workers = checks.integer(workers, "workers", low=1)
        if start_method not in ("spawn", "forkserver"):
            raise ValueError(f"start_method must be 'spawn' or 'forkserver', got {start_method!r}")
        self.workers = workers or os.cpu_count() or 1
        self.start_method = start_method

    def execute(self, configs: Sequence[RunConfig], progress: Progress) -> Iterator[RunResult]:
        if not configs:
            return
        context = multiprocessing.get_context(self.start_method)
        labels = {c.folder_name: run_label(c) for c in configs}
        finished: set[str] = set()
        holding: dict[int, str] = {}  # worker pid -> the unfinished run it started last
        losses: dict[str, int] = {}  # run -> how often its worker died under it
        unexplained = 0  # worker deaths in a row that no started message explains

        def drain(progress_queue: Any) -> None:
            while True:
                try:
                    message = progress_queue.get_nowait()
                except queue_module.Empty:
                    return
                kind, key = message[0], message[1]
                if key in finished:  # a late message of a run already collected
                    continue
                if kind == "started":
                    holding[message[3]] = key
                    progress.run_started(key, labels[key], message[2])
                else:
                    progress.generation(key, message[2], message[3])

        todo = list(configs)
        while todo:
            deaths: dict[int, int | None] = {}
            # A fresh queue for every pool: a worker killed while it writes to the queue
            # leaves the queue's lock held for good, and the next pool's workers would
            # hang on it (and the driver on them).
            progress_queue = context.Queue()
            try:
                passed = self._pool_pass(
                    todo, context, progress_queue, lambda q=progress_queue: drain(q), deaths
                )
                for pid, result in passed:
                    key = result.config.folder_name
                    if holding.get(pid) == key:  # (it may have started its next run)
                        del holding[pid]
                    finished.add(key)
                    yield result
                drain(progress_queue)  # a started message may still be in the queue
            finally:
                progress_queue.close()
                progress_queue.join_thread()  # the driver never writes: returns at once
            todo = [c for c in configs if c.folder_name not in finished]
            if not todo:
                break
            lost = sorted({holding[p] for p in deaths if holding.get(p, "") in labels})
            lost = [key for key in lost if key not in finished]
            how = ", ".join(sorted({exit_text(code) for code in deaths.values()}))
            if lost:
                unexplained = 0
                for key in lost:
                    losses[key] = losses.get(key, 0) + 1
                    if losses[key] >= MAX_ATTEMPTS:
                        raise RunFailedError(
                            f"run {labels[key]} ({key}) lost its worker process "
                            f"{losses[key]} times ({how}); giving up"
                        )
                    progress.note(
                        f"the worker process running {labels[key]} died ({how}); "
                        f"running it again (attempt {losses[key] + 1} of {MAX_ATTEMPTS})"
                    )
            else:
                unexplained += 1
                if unexplained >= MAX_ATTEMPTS:
                    raise RunFailedError(
                        f"worker processes keep dying ({how}) before starting a run; "
                        f"giving up{_hint_for_the_main_script()}"
                    )
                progress.note(f"a worker process died ({how}); restarting the pool")
            holding.clear()  # the pool is new: its workers hold nothing yet

    def _pool_pass(
        self,
        configs: list[RunConfig],
        context: Any,
        progress_queue: Any,
        drain: Any,
        deaths: dict[int, int | None],
    ) -> Iterator[tuple[int, RunResult]]:
        """One pool over ``configs``; yields ``(pid, result)`` until done or the pool
        breaks, filling ``deaths`` (pid -> exit code) with the workers that died."""
        pool = ProcessPoolExecutor(
            max_workers=min(self.workers, len(configs)),
            mp_context=context,
            initializer=_init_worker,
            initargs=(progress_queue, os.getpid()),
        )
        futures: dict[Future[tuple[int, RunResult]], RunConfig] = {
            pool.submit(_worker_run, config): config for config in configs
        }
        pending = set(futures)
        clean = False
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                drain()
                broken = False
                for future in done:
                    config = futures[future]
                    try:
                        yield future.result()
                    except BrokenProcessPool:
                        broken = True
                    except Exception as err:
                        raise _failed(config, err) from err
                if broken:
                    deaths.update(_dead_workers(pool))
                    return
            clean = True
        finally:
            if clean:
                pool.shutdown(wait=True)
            else:
                _stop_pool(pool)


def _dead_workers(pool: ProcessPoolExecutor) -> dict[int, int | None]:
    """The pool's workers that died on their own (not stopped by the executor), with
    their exit codes; all of them when that cannot be told apart."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    # The executor's manager thread ends the surviving workers (SIGTERM) and reaps them
    # all; waiting for it, rather than for the processes, leaves the reaping to it alone.
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(timeout=10)
    codes = {p.pid: p.exitcode for p in processes if p.pid is not None}
    died = {pid: code for pid, code in codes.items() if code not in (None, -signal.SIGTERM)}
    return died or codes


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
        if process.is_alive():  # stuck: SIGKILL cannot be ignored
            process.kill()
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
        connect_timeout: seconds to wait for the cluster at ``address`` (Ray itself
            would retry forever on an address where nothing answers).

    Raises:
        MissingExtraError: (an ImportError) when Ray is not installed (the ``ray`` extra).
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        connect_timeout: float = DEFAULT_CONNECT_TIMEOUT,
    ) -> None:
        require("ray", "ray", "the ray backend")
        if workers is not None:
            workers = checks.integer(workers, "workers", low=1)
        if address is not None:
            checks.instance(address, "address", str, "a Ray address such as 'auto' or 'host:6379'")
        self.address = address
        self.workers = workers or os.cpu_count() or 1
        self.connect_timeout = checks.real(
            connect_timeout, "connect_timeout", low=0.0, low_open=True
        )

    def execute(self, configs: Sequence[RunConfig], progress: Progress) -> Iterator[RunResult]:
        import ray
        from ray import exceptions as ray_errors

        if not configs:
            return
        lost_worker = (
            ray_errors.WorkerCrashedError,
            ray_errors.NodeDiedError,
            ray_errors.LocalRayletDiedError,
            ray_errors.ObjectLostError,
            ray_errors.OutOfMemoryError,
        )
        started_here = False
        refs: dict[Any, RunConfig] = {}
        attempts: dict[str, int] = {}
        if not ray.is_initialized():
            # ray.init replaces the driver's SIGTERM handler with a bare exit; keep the
            # caller's (the command line stops cleanly on SIGTERM, as on Ctrl-C).
            sigterm = signal.getsignal(signal.SIGTERM)
            if self.address:
                self._connect(ray)
            else:
                ray.init(
                    num_cpus=self.workers,
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=False,
                )
            if threading.current_thread() is threading.main_thread() and sigterm is not None:
                signal.signal(signal.SIGTERM, sigterm)
            started_here = True
        try:
            # Ray's own retries would rerun a lost run silently; retried here, reported.
            remote = ray.remote(num_cpus=1, max_retries=0)(execute_run)
            for config in configs:
                refs[remote.remote(config)] = config
                attempts[config.folder_name] = 1
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
                for ref in ready:
                    config = refs.pop(ref)
                    key = config.folder_name
                    try:
                        result = ray.get(ref)
                    except lost_worker as err:
                        why = str(err).strip().splitlines()[0] if str(err).strip() else ""
                        if attempts[key] >= MAX_ATTEMPTS:
                            raise RunFailedError(
                                f"run {run_label(config)} ({key}) lost its Ray worker "
                                f"{attempts[key]} times ({type(err).__name__}); giving up"
                            ) from err
                        attempts[key] += 1
                        progress.note(
                            f"the Ray worker running {run_label(config)} was lost "
                            f"({type(err).__name__}: {why[:120]}); running it again "
                            f"(attempt {attempts[key]} of {MAX_ATTEMPTS})"
                        )
                        refs[remote.remote(config)] = config
                        continue
                    except Exception as err:
                        raise _failed(config, err) from err
                    yield result
        finally:
            for ref in refs:  # runs still queued or running when stopped early
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()

    def _connect(self, ray: Any) -> None:
        """``ray.init(address)``, giving up after ``connect_timeout`` seconds.

        Raises:
            ValueError: in one line, when nothing answers at the address, Ray refuses
                the connection, or it does not complete in time.
        """
        address = str(self.address)
        timeout = self.connect_timeout
        hint = "start the cluster (ray start --head) or check --ray-address"
        endpoint = _host_port(address)
        if endpoint is not None:
            try:
                socket.create_connection(endpoint, timeout=timeout).close()
            except OSError as err:
                raise ValueError(
                    f"cannot reach the Ray cluster at {address}: {err.strerror or err}; {hint}"
                ) from None
        outcome: dict[str, BaseException | None] = {}

        def connect() -> None:
            try:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
                outcome["error"] = None
            except BaseException as err:  # handed to the waiting thread
                outcome["error"] = err

        # In a thread, so that it can be given up on; Ray warns there that it sets no
        # SIGTERM handler, which is what evalloc wants.
        quiet = logging.getLogger("ray._private.worker")
        level = quiet.level
        quiet.setLevel(logging.ERROR)
        thread = threading.Thread(target=connect, daemon=True, name="evalloc-ray-connect")
        thread.start()
        thread.join(timeout)
        quiet.setLevel(level)
        if thread.is_alive():
            raise ValueError(
                f"could not connect to the Ray cluster at {address} within {timeout:g} s "
                f"(--ray-timeout); {hint}"
            )
        error = outcome.get("error")
        if error is not None:
            first = str(error).strip().splitlines()[0] if str(error).strip() else repr(error)
            raise ValueError(f"cannot connect to the Ray cluster at {address}: {first}") from None


def _host_port(address: str) -> tuple[str, int] | None:
    """``(host, port)`` of ``host:port`` or ``ray://host:port``; None for ``auto`` and
    the like (Ray finds those itself)."""
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


BACKENDS: dict[str, type[Backend]] = {
    "serial": SerialBackend,
    "processes": ProcessBackend,
    "ray": RayBackend,
}


def make_backend(
    name: str,
    workers: int | None = None,
    ray_address: str | None = None,
    ray_timeout: float = DEFAULT_CONNECT_TIMEOUT,
) -> Backend:
    """A backend by name.

    Args:
        name: ``serial``, ``processes`` or ``ray``.
        workers: processes or Ray CPUs (ignored by ``serial``); all cores by default.
        ray_address: the Ray cluster to connect to (``ray`` only).
        ray_timeout: seconds to wait for that cluster (``ray`` only).

    Raises:
        ValueError: for an unknown name or a bad worker count.
        MissingExtraError: (an ImportError) for ``ray`` without Ray installed.
    """
    if name == "serial":
        return SerialBackend()
    if name == "processes":
        return ProcessBackend(workers)
    if name == "ray":
        return RayBackend(ray_address, workers, ray_timeout)
    raise ValueError(f"unknown backend {name!r}; known: {', '.join(BACKENDS)}")
