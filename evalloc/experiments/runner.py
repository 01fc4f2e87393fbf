"""Run a grid into a results folder, or one run into its folder, resuming whatever an
earlier attempt finished.

``run_grid`` validates every configuration first (unknown names, rejected parameters
and sizes that cannot work fail before anything runs), then works through a
:class:`~evalloc.experiments.storage.RunStore` over the results folder: locked (the
folder checked once: writable, new, empty or evalloc's), every run looked up once
(kept when its folder verifies; refused, naming the file, when its folder holds
anything evalloc did not write; else done), and each result written atomically as it
arrives. Killed at any point and started again with the same grid, it redoes only the
runs that had not been written, and ends with the same files as an uninterrupted grid.

``run_one`` does the same for a single run written into a folder of its own
(``evalloc run --out DIR``), through a store over that folder.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from evalloc.experiments.backends import Backend, SerialBackend, refuse_a_reimported_main
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import validate_configs
from evalloc.experiments.progress import Progress
from evalloc.experiments.provenance import code_commit
from evalloc.experiments.storage import RunStore, StoredRun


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
    store = RunStore.for_grid(results)
    with store.locked():
        stored: dict[RunConfig, StoredRun] = {}
        todo: list[RunConfig] = []
        redo: dict[RunConfig, str] = {}
        for config in configs:
            found = store.find(config)
            if found.run is not None:
                stored[config] = found.run
                continue
            if found.redo is not None:
                redo[config] = found.redo
            todo.append(config)
        store.check_space(todo, f"the grid's {len(todo)} unfinished runs")
        store.record_grid(configs)
        for config, reason in redo.items():
            progress.note(f"redoing {config.folder_name}: {reason}")
        progress.start(len(todo), len(stored))
        try:
            for result in backend.execute(todo, progress):
                stored[result.config] = store.write(result)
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
    store = RunStore.for_one_run(folder)
    with store.locked():
        found = store.find(config, force=force)
        if found.run is not None:
            return RunOutcome(run=found.run, reused=True, redone=None)
        store.check_space([config], "the run")
        if found.redo is not None:
            progress.note(f"redoing {folder}: {found.redo}")
        progress.start(1, 0)
        try:
            (result,) = list(backend.execute([config], progress))
            run = store.write(result)
            progress.run_finished(config.folder_name, result.wall_seconds)
        finally:
            progress.close()
    return RunOutcome(run=run, reused=False, redone=found.redo)
