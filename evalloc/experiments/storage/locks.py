"""Locks: one discipline for every writer, so that two evalloc processes never write one
folder at once.

A results folder is locked by ``fcntl.flock`` on its ``.lock`` (held by a grid while it
runs); a run folder by ``flock`` on the folder itself (no file added to the run) and,
inside an evalloc results folder, by that folder's ``.lock`` too. The OS releases a
``flock`` when its process dies, even by SIGKILL, so a killed writer never leaves a
stale lock behind.

:func:`locked_results` and :func:`locked_run` check the folder before they lock it;
:func:`results_lock` and :func:`run_locks` only lock, for a caller that made the same
checks already (:class:`~evalloc.experiments.storage.run_store.RunStore`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from evalloc.experiments.storage.crash_safe import ensure_marker, is_results_debris
from evalloc.experiments.storage.ownership import (
    NotOwnedError,
    check_results_folder,
    check_run_folder,
    refuse_inside_a_run,
)
from evalloc.experiments.storage.run_format import (
    LOCK_FILE,
    RESULTS_FORMAT,
    RESULTS_MARKER,
    json_format,
)

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


@contextmanager
def locked_results(results: Path) -> Iterator[Path]:
    """Hold an exclusive lock on a results folder and clear the debris of killed grids.

    Refuses, touching nothing, a folder that is neither new, empty nor evalloc's
    (:func:`check_results_folder`); otherwise creates it, marks it, and takes the lock
    (``fcntl.flock`` on ``.lock``, released by the OS when a process dies, even by
    SIGKILL), which keeps two grids, or a grid and ``evalloc run`` into one of its run
    folders, from writing at once. Holding it, temporary debris that is provably
    evalloc's is removed; anything else is left alone.

    Raises:
        ValueError: when ``results`` is a file, or another evalloc process holds the lock.
        NotOwnedError: when the folder is someone else's, or ``.lock`` is a link.
    """
    results = Path(results)
    check_results_folder(results)
    with results_lock(results):
        yield results


@contextmanager
def results_lock(results: Path) -> Iterator[Path]:
    """:func:`locked_results` without its check of the folder: creates and marks the
    folder, takes its lock and clears its provable debris. Call it only on a folder
    :func:`~evalloc.experiments.storage.ownership.check_results_folder` accepted.

    Raises:
        ValueError: when another evalloc process holds the lock.
        NotOwnedError: when ``.lock`` is a link.
    """
    results = Path(results)
    results.mkdir(parents=True, exist_ok=True)
    ensure_marker(results / RESULTS_MARKER, RESULTS_FORMAT)
    fd = _open_lock_file(results / LOCK_FILE)
    try:
        _lock(
            fd,
            f"another evalloc process is writing into {results}; wait for it or "
            "choose another --out folder",
        )
        for entry in sorted(os.scandir(results), key=lambda e: e.name):
            if is_results_debris(entry):
                os.unlink(entry.path)
        yield results
    finally:
        os.close(fd)


@contextmanager
def locked_run(folder: Path) -> Iterator[Path]:
    """Hold the locks a writer of one run folder needs (``evalloc run --out``), creating
    the folder.

    One discipline for every writer: a run folder is locked by ``fcntl.flock`` on the
    folder itself (no file added to the run; released by the OS when the process
    dies), and a run folder inside an evalloc results folder also by that folder's
    ``.lock``, which a grid holds while it runs. So two ``evalloc run`` commands on one
    folder, or a grid and ``evalloc run --force`` into one of its runs, never both write.

    Raises:
        ValueError: when another evalloc process holds a lock.
        NotOwnedError: when ``folder`` is a file or a symbolic link (what is inside a
            real folder is the caller's to check: a finished run is kept as it is).
    """
    folder = Path(folder)
    if os.path.islink(folder) or (os.path.lexists(folder) and not folder.is_dir()):
        check_run_folder(folder)  # raises, saying what is there
    refuse_inside_a_run(folder, "a run", include_self=False)
    with run_locks(folder):
        yield folder


@contextmanager
def run_locks(folder: Path) -> Iterator[Path]:
    """:func:`locked_run` without its checks of the folder: takes the lock of every
    evalloc results folder above it, creates it and locks it. Call it only on a folder
    that is no link, no file and not inside a run folder
    (:func:`~evalloc.experiments.storage.ownership.refuse_inside_a_run`).

    Raises:
        ValueError: when another evalloc process holds a lock.
    """
    folder = Path(folder)
    fds: list[int] = []
    try:
        for parent in Path(os.path.abspath(folder)).parents:
            if json_format(parent / RESULTS_MARKER) == RESULTS_FORMAT:
                fds.append(_open_lock_file(parent / LOCK_FILE))
                _lock(
                    fds[-1],
                    f"another evalloc process (a grid?) is writing into {parent}, which "
                    f"holds {folder}; wait for it or choose another --out folder",
                )
        folder.mkdir(parents=True, exist_ok=True)
        with run_folder_lock(folder):
            yield folder
    finally:
        for fd in fds:
            os.close(fd)


@contextmanager
def run_folder_lock(folder: Path) -> Iterator[None]:
    """Hold ``fcntl.flock`` on a run folder itself (nothing to lock while it does not
    exist: a writer that creates it meanwhile is stopped by the results folder's lock).

    Raises:
        ValueError: when another evalloc process holds it.
    """
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _NOFOLLOW)
    except (FileNotFoundError, NotADirectoryError):
        yield
        return
    except OSError as err:
        raise NotOwnedError(
            folder, f"{folder} cannot be opened as a folder ({err.strerror})"
        ) from None
    try:
        _lock(
            fd,
            f"another evalloc process is writing the run in {folder}; wait for it or "
            "choose another --out folder",
        )
        yield
    finally:
        os.close(fd)


def _open_lock_file(path: Path) -> int:
    """Open (creating) a lock file, never through a symbolic link."""
    try:
        return os.open(
            path, os.O_RDWR | os.O_CREAT | _NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o644
        )
    except OSError:
        if os.path.islink(path) or (os.path.lexists(path) and not os.path.isfile(path)):
            raise NotOwnedError(
                path, f"{path} is not a plain file (a link?); evalloc will not open it to lock"
            ) from None
        raise


def _lock(fd: int, message: str) -> None:
    """``flock`` ``fd`` exclusively without waiting, or raise ``ValueError(message)``."""
    try:
        import fcntl
    except ImportError:  # Windows: no flock; concurrent writers are the user's business
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise ValueError(message) from None
