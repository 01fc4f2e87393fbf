"""Writing a run: its files staged, then moved into its folder in an order that a kill
at any step leaves either the old run or an unfinished one, never a mix that verifies.

A run is written into a temporary folder inside its folder (``.tmp-<writer pid>-<8 hex
digits>``, stamped ``.evalloc-staging``; :mod:`~evalloc.experiments.storage.crash_safe`),
each file flushed to disk, then moved into place file by file with ``os.replace``. First
comes the marker in its *writing* form, which lists the sha256 of every file the write
may leave in the folder (the new files and the old ones it replaces); then the data
files; then the marker in its final form (the sha256 of the new data files);
``summary.json`` last. A run counts as finished only when
:func:`~evalloc.experiments.storage.verify.verify_run` accepts it. Writing in place
(rather than renaming a whole folder) works for any folder the user names, the current
one or a mount point included.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from evalloc import __version__
from evalloc.experiments.execute import RunResult
from evalloc.experiments.provenance import code_commit
from evalloc.experiments.storage.crash_safe import (
    fsync_dir,
    remove_staging_debris,
    staging_name,
    staging_stamp,
    write_synced,
)
from evalloc.experiments.storage.ownership import check_run_folder, refuse_inside_a_run
from evalloc.experiments.storage.run_format import (
    CONFIG,
    FORMAT,
    RUN_FILES,
    RUN_MARKER,
    STAGING_STAMP,
    SUMMARY,
    StoredRun,
    csv_bytes,
    json_bytes,
    npy_bytes,
    sha256,
)


def write_run(result: RunResult, folder: Path) -> StoredRun:
    """Write a run's result into ``folder``, replacing the stale run that was there.

    Args:
        result: what the run measured.
        folder: the run's folder: new, empty, or one evalloc wrote (its parents are
            created if needed).

    Returns:
        The stored, verified run.

    Raises:
        NotOwnedError: when ``folder`` holds anything evalloc did not write (nothing is
            touched then).
    """
    folder = Path(folder)
    refuse_inside_a_run(folder, "a run", include_self=False)
    return write_proven_run(result, folder, check_run_folder(folder))


def write_proven_run(result: RunResult, folder: Path, present: dict[str, str]) -> StoredRun:
    """:func:`write_run` into a folder whose checks are done: not inside a run folder,
    and ``present``, the sha256 of its run files by name, is what
    :func:`~evalloc.experiments.storage.ownership.check_run_folder` proved evalloc's.
    The writing marker lists those hashes, so they must be the files there now."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    remove_staging_debris(folder)
    staging = folder / staging_name()
    staging.mkdir()
    try:
        write_synced(staging / STAGING_STAMP, staging_stamp(staging.name))
        payloads: dict[str, bytes] = {CONFIG: json_bytes(result.config.to_dict())}
        arrays = {
            "returns.npy": result.returns,
            "choices.npy": result.choices,
            "champion_returns.npy": result.champion_returns,
        }
        for name, array in arrays.items():
            payloads[name] = npy_bytes(array)
        payloads["generations.csv"] = csv_bytes(result.generations)
        if result.champion is not None:
            payloads["champion.json"] = json_bytes(
                {k: np.asarray(v).tolist() for k, v in result.champion.items()}
            )
        # The marker binds itself to its folder: it lists the sha256 of the files it
        # came with (a function of the configuration alone, as they are).
        marker = json_bytes(
            {
                "format": FORMAT,
                "evalloc_version": __version__,
                "files": {name: sha256(data) for name, data in sorted(payloads.items())},
            }
        )
        manifest: dict[str, dict[str, Any]] = {
            RUN_MARKER: {"sha256": sha256(marker), "bytes": len(marker)}
        }
        for name, data in payloads.items():
            write_synced(staging / name, data)
            entry: dict[str, Any] = {"sha256": sha256(data), "bytes": len(data)}
            if name in arrays:
                entry["shape"] = list(arrays[name].shape)
                entry["dtype"] = str(arrays[name].dtype)
            manifest[name] = entry
        summary = {
            "format": FORMAT,
            "evalloc_version": __version__,
            "config_digest": result.config.digest,
            "online_mean_return": result.online_mean_return,
            "champion_mean_return": result.champion_mean_return,
            "episodes": int(result.returns.shape[0]),
            "generations": len(result.generations),
            "wall_seconds": result.wall_seconds,
            "generation_wall_seconds": result.generation_wall_seconds,
            "code_commit": code_commit(),
            "files": manifest,  # the final marker too: a write not finished never verifies
        }
        summary_bytes = json_bytes(summary)
        write_synced(staging / SUMMARY, summary_bytes)
        # The writing marker vouches for every file the folder may hold until the
        # write ends: the new bytes and the old ones (already proven evalloc's).
        writing: dict[str, set[str]] = {name: {v} for name, v in present.items()}
        for name, entry in manifest.items():
            writing.setdefault(name, set()).add(entry["sha256"])
        writing.setdefault(SUMMARY, set()).add(sha256(summary_bytes))
        writing_marker = json_bytes(
            {
                "format": FORMAT,
                "evalloc_version": __version__,
                "writing": {name: sorted(v) for name, v in sorted(writing.items())},
            }
        )
        write_synced(staging / RUN_MARKER, writing_marker)
        fsync_dir(staging)
        _commit(staging, folder, list(payloads), marker)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)  # our own temporary folder
        raise
    return StoredRun(folder=folder, config=result.config, summary=summary)


def _commit(staging: Path, folder: Path, names: list[str], marker: bytes) -> None:
    """Move the staged files into ``folder``: the writing marker first, then the data
    files, the final marker, and the summary last.

    Killed at any point before the summary, the folder holds a marker that vouches for
    every file there (the writing marker: old or new; the final one: the new files)
    and no summary, so the next write may redo it; never a mix that verifies, nor a
    file evalloc cannot prove is its own.
    """
    os.replace(staging / RUN_MARKER, folder / RUN_MARKER)
    fsync_dir(folder)
    (folder / SUMMARY).unlink(missing_ok=True)
    for stale in sorted(RUN_FILES - {RUN_MARKER, SUMMARY, *names}):
        (folder / stale).unlink(missing_ok=True)  # e.g. a champion.json the new run lacks
    for name in names:
        os.replace(staging / name, folder / name)
    # Every data file is now the new one, which the final marker lists: it can replace
    # the writing marker before the summary lands, so that the summary stays the last
    # step (a run whose summary is there is finished; nothing remains to be stopped).
    _finish_marker(folder, staging, marker)
    fsync_dir(folder)  # the data files' and marker's names are durable before the summary's
    os.replace(staging / SUMMARY, folder / SUMMARY)
    fsync_dir(folder)
    (staging / STAGING_STAMP).unlink()
    staging.rmdir()
    fsync_dir(folder)


def _finish_marker(folder: Path, staging: Path, marker: bytes) -> None:
    """Replace the writing marker with the final one (whose bytes depend on the
    configuration alone, as every run file but the summary's timing does)."""
    write_synced(staging / RUN_MARKER, marker)
    os.replace(staging / RUN_MARKER, folder / RUN_MARKER)
