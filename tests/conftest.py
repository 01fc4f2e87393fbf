"""The whole suite's set-up: numba's kernels are compiled once, before the test workers start.

``python -m pytest`` runs the suite on every core (pytest-xdist, ``-n auto`` in
pyproject.toml). numba's on-disk cache (``cache=True``) is not safe for two processes
that add different signatures of one function at once: each numbers its new entry from
the index it read, so both can write the same data file, and the index may end up naming
the other's machine code. A fresh clone (CI) or an edited kernel's file has no valid cache,
so before the workers start, the controlling process runs ``evalloc warm-up`` (every
domain kernel, allocator rule and compiled generation loop, :mod:`evalloc.warmup`) in one
process of its own; the workers then load what it cached. On a warm cache it costs a few
seconds, after a change to the kernels about 140 s of CPU (what the tests would compile
anyway). It runs for the whole suite only (``python -m pytest`` without paths, as CI runs
it): a run of a few named files would wait minutes for kernels it may not use.
Serially (``-n 0``) it is skipped, as one process has no one to race.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

_WARM_UP: dict[str, object] = {}


def _runs_workers(config: pytest.Config) -> bool:
    """Whether this is the controlling process of a parallel run of the whole suite."""
    if hasattr(config, "workerinput") or config.option.collectonly:
        return False
    if config.args_source != pytest.Config.ArgsSource.TESTPATHS:  # paths named: a part
        return False
    return bool(getattr(config.option, "numprocesses", 0)) and config.option.dist != "no"


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the kernels in one process before pytest-xdist starts its workers
    (xdist starts them in its own ``pytest_sessionstart``, which runs last)."""
    if not _runs_workers(session.config):
        return
    began = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "evalloc.cli", "warm-up"], capture_output=True, text=True
    )
    _WARM_UP.update(seconds=time.perf_counter() - began, done=done)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """Say what the warm-up took; if it failed, show why (the tests fail on it too)."""
    if not _WARM_UP:
        return
    done = _WARM_UP["done"]
    assert isinstance(done, subprocess.CompletedProcess)
    seconds = _WARM_UP["seconds"]
    if done.returncode == 0:
        terminalreporter.write_line(f"evalloc warm-up before the workers: {seconds:.1f} s wall")
    else:
        terminalreporter.write_line(
            f"evalloc warm-up before the workers failed (exit {done.returncode}):\n"
            + done.stderr[-3000:],
            red=True,
        )
