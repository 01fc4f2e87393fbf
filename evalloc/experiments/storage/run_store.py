"""The one interface the runner writes results through: :class:`RunStore`.

Why one object rather than the dozen functions behind it: each check is made where the
store is at that step, once. The folder's checks (it is no link, it can be written, it
is new, empty or evalloc's, it is not inside a run folder) are made when the store is
locked; a run folder's verification (which reads and checksums every file) and the
proof that evalloc may replace what is in it are made once, when the run is looked up,
and the proof is kept for the write. The functions themselves each check on their own
(``write_run`` proves its folder again, ``locked_results`` checks the results folder
again), which is right for a caller using one of them, and is what made one command
check the same folder two and three times.

Between looking a run up and writing it, the locks keep every other evalloc process
out. What could still change the folder is a hand edit, so the store writes on its
proof only if the run folder's entries are as it saw them (names, inodes, sizes and
times, by ``stat``; no file is read); otherwise it proves the folder afresh, as
:func:`~evalloc.experiments.storage.writing.write_run` does, refusing what is not
evalloc's. The folders above the run folder are not watched meanwhile.

One protocol for a grid and for a single run::

    store = RunStore.for_grid(results)  # or RunStore.for_one_run(folder)
    with store.locked():
        found = store.find(config)  # a finished run to keep, or why it is redone
        store.check_space(unfinished, "the grid's 3 unfinished runs")
        store.record_grid(configs)  # grid.json (a grid only)
        run = store.write(result)  # for each result, as it arrives
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult
from evalloc.experiments.storage.crash_safe import remove_staging_debris, write_json_atomic
from evalloc.experiments.storage.locks import results_lock, run_folder_lock, run_locks
from evalloc.experiments.storage.ownership import (
    check_results_folder,
    check_run_folder,
    refuse_inside_a_run,
)
from evalloc.experiments.storage.run_format import GRID_FILE, GRID_FORMAT, StoredRun
from evalloc.experiments.storage.space import check_free_space, check_writable, run_bytes
from evalloc.experiments.storage.verify import CorruptRunError, verify_run
from evalloc.experiments.storage.writing import write_proven_run, write_run

# A folder's entries as stat saw them: (name, inode, mode, size, mtime, ctime) each.
_Entries = frozenset[tuple[str, int, int, int, int, int]]


@dataclass(frozen=True)
class Found:
    """What a run's folder holds, as :meth:`RunStore.find` found it.

    Attributes:
        run: the finished run of the configuration asked for, to keep as it is; None
            when the run is to be done.
        redo: why the folder's run is redone (unfinished, damaged, or a finished run of
            another configuration, replaced by request); None for a new or empty
            folder, and for a kept run.
    """

    run: StoredRun | None
    redo: str | None


@dataclass(frozen=True)
class _Proof:
    """What :meth:`RunStore.find` proved of a folder it will write: the sha256 of its
    run files, by name, all evalloc's; and its entries as they were then."""

    present: dict[str, str]
    entries: _Entries | None


class RunStore:
    """Where the runs of a grid, or one run, live on disk, and the one way to read and
    write them: locked, checked once, verified once.

    Build it with :meth:`for_grid` (a results folder: run ``c`` lives in
    ``results / c.folder_name``) or :meth:`for_one_run` (one run's own folder), then
    use it inside :meth:`locked`.
    """

    def __init__(self, root: Path | str, one_run: bool) -> None:
        self.root = Path(root)
        self.one_run = one_run
        self._proofs: dict[RunConfig, _Proof] = {}
        self._locked = False

    @classmethod
    def for_grid(cls, results: Path | str) -> RunStore:
        """The store of a results folder, each run in a folder of its own inside it."""
        return cls(results, one_run=False)

    @classmethod
    def for_one_run(cls, folder: Path | str) -> RunStore:
        """The store of a single run's own folder (``evalloc run --out DIR``)."""
        return cls(folder, one_run=True)

    def folder(self, config: RunConfig) -> Path:
        """The folder of the run of ``config``."""
        return self.root if self.one_run else self.root / config.folder_name

    @contextmanager
    def locked(self) -> Iterator[RunStore]:
        """Check the store's folder once, then hold its locks.

        A results folder must be new, empty or evalloc's (no link, not inside a run
        folder) and writable; it is created, marked and locked, and the provable debris
        of killed grids is cleared. A run folder must be no link, writable and not
        inside a run folder; it is created and locked, with every evalloc results
        folder above it. Nothing is created before the checks pass.

        Raises:
            ValueError: when the folder cannot be written, or another evalloc process
                holds a lock.
            NotOwnedError: when the folder is someone else's, a link, or inside a run.
        """
        if self.one_run:
            if os.path.islink(self.root):
                check_run_folder(self.root)  # refuses the link before the probe writes through it
            check_writable(self.root)
            refuse_inside_a_run(self.root, "a run", include_self=False)
            lock = run_locks(self.root)
        else:
            check_results_folder(self.root)  # before the lock creates anything, or the probe writes
            check_writable(self.root)
            lock = results_lock(self.root)
        with lock:
            self._locked = True
            try:
                yield self
            finally:
                self._locked = False

    def find(self, config: RunConfig, force: bool = True) -> Found:
        """The finished run of ``config`` to keep, or why its folder is (re)done.

        The folder is verified once. A run to do is also proven replaceable here (every
        file in its folder is evalloc's), before any episode, and the proof is kept for
        :meth:`write`.

        Args:
            config: the run.
            force: replace a finished run of *another* configuration found in its
                folder (a grid always does: its folders are named by configuration).

        Raises:
            ValueError: (without ``force``) for a finished run of another configuration.
            NotOwnedError: for a folder holding anything evalloc did not write.
        """
        self._require_locked("find")
        folder = self.folder(config)
        with self._run_lock(folder):  # an `evalloc run` writing it stops a grid here
            verified: StoredRun | CorruptRunError
            try:
                verified = verify_run(folder)
            except CorruptRunError as err:
                verified = err
                reason = str(err)  # unfinished or damaged: redo it
            else:
                if verified.config == config:
                    remove_staging_debris(folder)  # a writer stopped after its summary landed
                    return Found(run=verified, redo=None)
                if not force:
                    raise ValueError(
                        f"{folder} holds a finished run of another configuration; use "
                        "--force to replace it"
                    )
                reason = f"{folder}: holds {verified.config}, expected {config}"
            present = check_run_folder(
                folder, verified
            )  # refuses, naming it, what is not evalloc's
            self._proofs[config] = _Proof(present, _entries(folder))
            if not folder.exists() or not any(folder.iterdir()):
                return Found(run=None, redo=None)
            return Found(run=None, redo=reason)

    def check_space(self, configs: Sequence[RunConfig], what: str) -> None:
        """Raise ``ValueError`` unless the file system has room for the runs of
        ``configs`` (``what`` names them in the message)."""
        check_free_space(self.root, sum(run_bytes(c) for c in configs), what)

    def record_grid(self, configs: Sequence[RunConfig]) -> None:
        """Write the results folder's ``grid.json``: every run of the grid, in order."""
        if self.one_run:
            raise TypeError("a single run's folder holds no grid.json; use RunStore.for_grid")
        self._require_locked("record_grid")
        write_json_atomic(
            self.root / GRID_FILE,
            {"format": GRID_FORMAT, "runs": [c.to_dict() for c in configs]},
        )

    def write(self, result: RunResult) -> StoredRun:
        """Write a run's result into its folder, replacing the stale run there.

        Written on the proof :meth:`find` made when the folder is as it was then;
        otherwise (not looked up, or changed by hand since) proven afresh.

        Raises:
            NotOwnedError: when the folder now holds anything evalloc did not write.
        """
        self._require_locked("write")
        folder = self.folder(result.config)
        proof = self._proofs.pop(result.config, None)
        with self._run_lock(folder):
            if proof is None or _entries(folder) != proof.entries:
                return write_run(result, folder)
            return write_proven_run(result, folder, proof.present)

    def _run_lock(self, folder: Path) -> contextlib.AbstractContextManager[None]:
        """A run folder's own lock: held throughout by a one-run store (:func:`run_locks`;
        flock would refuse this process a second one), taken per run in a grid."""
        return contextlib.nullcontext() if self.one_run else run_folder_lock(folder)

    def _require_locked(self, method: str) -> None:
        if not self._locked:
            raise RuntimeError(f"RunStore.{method} needs the store locked: `with store.locked():`")


def _entries(folder: Path) -> _Entries | None:
    """The entries of ``folder`` as ``stat`` sees them (links not followed), or None
    when there is no folder: any change to a file there changes its ctime."""
    try:
        entries = list(os.scandir(folder))
    except (FileNotFoundError, NotADirectoryError):
        return None
    found = set()
    for entry in entries:
        info = entry.stat(follow_symlinks=False)
        found.add(
            (
                entry.name,
                info.st_ino,
                info.st_mode,
                info.st_size,
                info.st_mtime_ns,
                info.st_ctime_ns,
            )
        )
    return frozenset(found)
