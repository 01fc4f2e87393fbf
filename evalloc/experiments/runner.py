"""Run a grid into a results folder, or one run into its folder, resuming whatever an
earlier attempt finished.

``run_grid`` validates every configuration first (unknown names, rejected parameters
and sizes that cannot work fail before anything runs), checks that the results folder
can be written and is new, empty or evalloc's, takes the folder's lock, keeps every run
whose folder verifies (:func:`~evalloc.experiments.storage.verify_run`), refuses to
redo a run whose folder holds anything evalloc did not write, and executes the rest on
the chosen backend, writing each result atomically as it arrives. Killed at
any point and started again with the same grid, it redoes only the runs that had not
been written, and ends with the same files as an uninterrupted grid.

``run_one`` does the same for a single run written into a folder of its own
(``evalloc run --out DIR``), under a lock on that folder.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from evalloc.experiments.backends import Backend, SerialBackend, refuse_a_reimported_main
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import validate_configs
from evalloc.experiments.progress import Progress
from evalloc.experiments.provenance import code_commit
from evalloc.experiments.storage import (
    GRID_FILE,
    GRID_FORMAT,
    CorruptRunError,
    StoredRun,
    check_free_space,
    check_results_folder,
    check_run_folder,
    check_writable,
    locked_results,
    locked_run,
    remove_staging_debris,
    run_bytes,
    run_folder_lock,
    verify_run,
    write_json_atomic,
    write_run,
)


@dataclass(frozen=True)
class GridOutcome:
    """What :func:`run_grid` did.

    Attributes:
        runs: every run of the grid, verified, in grid order.
        reused: runs that were already finished and kept.
        executed: runs executed now.
        wall_seconds: the grid's wall time (this attempt).
    """

    runs: list[StoredRun]
    reused: int
    executed: int
    wall_seconds: float


def run_grid(
    configs: Iterable[RunConfig],
    results: Path | str,
    backend: Backend | None = None,
    progress: Progress | None = None,
) -> GridOutcome:
    """Execute every unfinished run of a grid and write it under ``results``.

    Args:
        configs: the grid's runs (e.g. ``Grid.configs()``); duplicates are refused.
        results: the results folder; run ``c`` lives in ``results / c.folder_name``.
        backend: where runs execute (serial by default).
        progress: progress reporting (none by default).

    Returns:
        The outcome, with every run verified.

    Raises:
        ValueError: for invalid configurations, duplicates, a results path that is a
            file or cannot be written, too little disk space, or a folder locked by
            another grid; checked before any run starts.
        NotOwnedError: (a ValueError) when the results folder, or a run folder that
            would be redone, holds anything evalloc did not write; nothing is touched.
        RunFailedError: when a run raises (finished runs stay written).
    """
    refuse_a_reimported_main()
    began = time.perf_counter()
    code_commit()  # pinned now: the code the runs start with, whatever changes later
    configs = list(configs)
    if len(set(configs)) != len(configs):
        raise ValueError("the grid lists the same run twice")
    validate_configs(configs)
    backend = backend if backend is not None else SerialBackend()
    progress = progress if progress is not None else Progress()
    results = Path(results)
    check_results_folder(results)  # before the lock creates anything, or the probe writes
    check_writable(results)
    with locked_results(results):
        stored: dict[RunConfig, StoredRun] = {}
        todo: list[RunConfig] = []
        redo: dict[RunConfig, str] = {}
        for config in configs:
            folder = results / config.folder_name
            with run_folder_lock(folder):  # an `evalloc run` writing it stops the grid here
                kept, reason = _finished_or_redo(folder, config)
            if kept is not None:
                stored[config] = kept
                continue
            if reason is not None:
                redo[config] = reason
            todo.append(config)
        check_free_space(
            results, sum(run_bytes(c) for c in todo), f"the grid's {len(todo)} unfinished runs"
        )
        write_json_atomic(
            results / GRID_FILE,
            {"format": GRID_FORMAT, "runs": [c.to_dict() for c in configs]},
        )
        for config, reason in redo.items():
            progress.note(f"redoing {config.folder_name}: {reason}")
        progress.start(len(todo), len(stored))
        try:
            for result in backend.execute(todo, progress):
                folder = results / result.config.folder_name
                with run_folder_lock(folder):
                    run = write_run(result, folder)
                stored[result.config] = run
                progress.run_finished(result.config.folder_name, result.wall_seconds)
        finally:
            progress.close()
    return GridOutcome(
        runs=[stored[c] for c in configs],
        reused=len(configs) - len(todo),
        executed=len(todo),
        wall_seconds=time.perf_counter() - began,
    )


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`run_one` did.

    Attributes:
        run: the verified run.
        reused: True when the folder already held this finished run.
        redone: why an unfinished or damaged run in the folder was redone (or None).
    """

    run: StoredRun
    reused: bool
    redone: str | None


def run_one(
    config: RunConfig,
    folder: Path | str,
    backend: Backend | None = None,
    progress: Progress | None = None,
    force: bool = False,
) -> RunOutcome:
    """Execute one run into ``folder`` unless it already holds it finished.

    Args:
        config: the run.
        folder: the run's own folder (not a results folder of many runs).
        backend: where it executes (serial by default; a serial backend may run the
            run's episode workers on a pool, which changes no number).
        progress: progress reporting (none by default).
        force: replace a finished run of *another* configuration found in ``folder``.

    Returns:
        The outcome, with the run verified.

    Raises:
        ValueError: for an invalid configuration, a folder that cannot be written, too
            little disk space, another process writing the folder, or (without
            ``force``) a finished run of another configuration there.
        NotOwnedError: when ``folder`` holds anything evalloc did not write.
        RunFailedError: when the run raises.
    """
    code_commit()  # pinned before the run, as in run_grid
    validate_configs([config])
    backend = backend if backend is not None else SerialBackend()
    progress = progress if progress is not None else Progress()
    folder = Path(folder)
    if os.path.islink(folder):
        check_run_folder(folder)  # refuses the link before the probe could write through it
    check_writable(folder)
    with locked_run(folder):
        kept, reason = _finished_or_redo(folder, config, force=force)
        if kept is not None:
            return RunOutcome(run=kept, reused=True, redone=None)
        check_free_space(folder, run_bytes(config), "the run")
        if reason is not None:
            progress.note(f"redoing {folder}: {reason}")
        progress.start(1, 0)
        try:
            (result,) = list(backend.execute([config], progress))
            run = write_run(result, folder)
            progress.run_finished(config.folder_name, result.wall_seconds)
        finally:
            progress.close()
    return RunOutcome(run=run, reused=False, redone=reason)


def _finished_or_redo(
    folder: Path, config: RunConfig, force: bool = True
) -> tuple[StoredRun | None, str | None]:
    """The finished run of ``config`` in ``folder``, or why the folder must be (re)done.

    Returns:
        ``(run, None)`` for a finished run of ``config``; ``(None, reason)`` for a
        folder to redo (unfinished, damaged); ``(None, None)`` for a new or empty one.

    Raises:
        ValueError: (without ``force``) for a finished run of another configuration.
        NotOwnedError: for a folder holding anything evalloc did not write.
    """
    # One verification (it reads and checksums every file): a finished run of another
    # configuration is told from an unfinished or damaged one by its config afterwards.
    try:
        found = verify_run(folder)
    except CorruptRunError as err:
        reason = str(err)  # unfinished or damaged: redo it
    else:
        if found.config == config:
            remove_staging_debris(folder)  # a writer stopped after its summary landed
            return found, None
        if not force:
            raise ValueError(
                f"{folder} holds a finished run of another configuration; use --force to replace it"
            )
        reason = f"{folder}: holds {found.config}, expected {config}"
    check_run_folder(folder)  # refuses, naming the file, what is not evalloc's
    if not folder.exists() or not any(folder.iterdir()):
        return None, None
    return None, reason
