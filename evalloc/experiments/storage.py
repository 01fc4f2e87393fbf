"""Results on disk: one folder per run, open formats, written atomically, verified on read.

A run folder holds

=======================  ==========================================================
``config.json``          the :class:`~evalloc.experiments.config.RunConfig`
``returns.npy``          (N,) float64, every on-line episode's return, in order
``choices.npy``          (N,) int32, the candidate (index in its generation)
``champion_returns.npy`` (champion_episodes,) float64, the final champion's episodes
``generations.csv``      one row per generation (mean return, best estimate, episodes, ...)
``champion.json``        the champion network's arrays (when it is a Network)
``summary.json``         written last: the headline numbers, the timing, and a manifest
                         with the sha256, size, shape and dtype of every other file
=======================  ==========================================================

No file needs pickle: ``.npy`` files load with ``allow_pickle=False``. Every file but
the timing fields of ``summary.json`` is a function of the configuration alone, so the
same run gives byte-identical files on every backend.

``.evalloc-run``, a small marker of the run format and the evalloc version, is the
first file to land in a run folder: it is what proves the folder is evalloc's.

Atomicity: a run is written into a temporary folder inside its folder (named
``.tmp-<writer pid>-<8 hex digits>`` and stamped with ``.evalloc-staging``, which names
that folder and that pid), each file flushed to disk, then moved into place file by file
with ``os.replace``. First comes the marker in its *writing* form, which lists the
sha256 of every file the write may leave in the folder (the new files and the old ones
it replaces); then the data files; then the marker in its final form (the sha256 of the
new data files); ``summary.json`` last. A run counts as finished only when
:func:`verify_run` accepts it (every hash, size, shape and headline number checks
out). Writing in place (rather than renaming a whole folder) works for any folder the
user names, the current one or a mount point included.

Ownership: evalloc deletes or replaces only what it can prove it wrote, and the proof is
the bytes. A file in a run folder is evalloc's when its sha256 is one the folder's
marker (the data files it came with, or while a write is under way every file that
write may leave) or its summary manifest lists for that name; ``summary.json`` when it is an
evalloc summary that agrees with the files it lists. A file that matches neither is not
damage to repair: it proves evalloc did not write it, so evalloc refuses
(:class:`NotOwnedError`) and moves nothing. A marker copied into another folder vouches
for nothing there: it lists the hashes of the files it was written with. A results
folder is evalloc's when it holds ``.evalloc-results`` (or an evalloc ``grid.json``), a
report folder when it holds ``.evalloc-report``; no run, grid or report is written
inside a run folder. Temporary debris is removed only when it is provably evalloc's
(its stamp names it and its writer, and that writer is gone); symbolic links are never
followed to write or delete.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
import secrets
import shutil
import stat
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evalloc import __version__
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult
from evalloc.experiments.provenance import code_commit

FORMAT = "evalloc-run/1"
GRID_FORMAT = "evalloc-grid/1"
RESULTS_FORMAT = "evalloc-results/1"
REPORT_FORMAT = "evalloc-report/1"
SUMMARY = "summary.json"
CONFIG = "config.json"
RUN_MARKER = ".evalloc-run"
RESULTS_MARKER = ".evalloc-results"
REPORT_MARKER = ".evalloc-report"
ARRAY_FILES = ("returns.npy", "choices.npy", "champion_returns.npy")
REQUIRED_FILES = (CONFIG, *ARRAY_FILES, "generations.csv")
RUN_FILES = frozenset({RUN_MARKER, *REQUIRED_FILES, "champion.json", SUMMARY})
TEMP_PREFIX = ".tmp-"
TRASH_PREFIX = ".trash-"  # debris of evalloc before 0.2 (whole-folder replacement)
STAGING_STAMP = ".evalloc-staging"  # inside a temporary folder: names it and its writer
STAGING_FORMAT = "evalloc-staging/1"
LOCK_FILE = ".lock"
GRID_FILE = "grid.json"
# The columns of a report's runs.csv.
RUNS_CSV_COLUMNS = (
    "domain",
    "method",
    "searcher",
    "searcher_params",
    "allocator",
    "allocator_params",
    "prior",
    "episode_workers",
    "seed",
    "population",
    "generations",
    "episodes_per_generation",
    "champion_episodes",
    "online_mean_return",
    "champion_mean_return",
    "wall_seconds",
    "code_commit",
    "folder",
)
# Temporary folders inside a run folder: .tmp-<writer pid>-<8 hex digits>.
_STAGING = re.compile(r"\.tmp-(\d+)-[0-9a-f]{8}")
# The temporary file of write_json_atomic: .tmp-<name>-<pid>-<hex>.
_JSON_TEMP = re.compile(r"\.tmp-(.+)-(\d+)-[0-9a-f]{8}")


class CorruptRunError(ValueError):
    """A run folder that is missing, incomplete, altered or not the expected run."""


class NotOwnedError(ValueError):
    """A file or folder evalloc did not write, where it would have to delete or replace it.

    Attributes:
        path: the offending file or folder.
    """

    def __init__(self, path: Path, message: str) -> None:
        super().__init__(message)
        self.path = Path(path)


@dataclass(frozen=True)
class StoredRun:
    """A verified run folder.

    Attributes:
        folder: where it is.
        config: its configuration.
        summary: the parsed ``summary.json``.
    """

    folder: Path
    config: RunConfig
    summary: dict[str, Any]

    def returns(self) -> np.ndarray:
        """(G * e,) float64 on-line returns."""
        return np.load(self.folder / "returns.npy", allow_pickle=False)

    def choices(self) -> np.ndarray:
        """(G * e,) int32 candidate choices."""
        return np.load(self.folder / "choices.npy", allow_pickle=False)

    def champion_returns(self) -> np.ndarray:
        """(champion_episodes,) float64 returns of the final champion."""
        return np.load(self.folder / "champion_returns.npy", allow_pickle=False)

    def generations(self) -> list[dict[str, str]]:
        """The rows of ``generations.csv`` (values as strings)."""
        with open(self.folder / "generations.csv", newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))


# ----------------------------------------------------------------------------- writing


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
    present = check_run_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    remove_staging_debris(folder)
    staging = folder / f"{TEMP_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
    staging.mkdir()
    try:
        _write_synced(
            staging / STAGING_STAMP,
            _json_bytes({"format": STAGING_FORMAT, "folder": staging.name, "pid": os.getpid()}),
        )
        payloads: dict[str, bytes] = {CONFIG: _json_bytes(result.config.to_dict())}
        arrays = {
            "returns.npy": result.returns,
            "choices.npy": result.choices,
            "champion_returns.npy": result.champion_returns,
        }
        for name, array in arrays.items():
            payloads[name] = _npy_bytes(array)
        payloads["generations.csv"] = _csv_bytes(result.generations)
        if result.champion is not None:
            payloads["champion.json"] = _json_bytes(
                {k: np.asarray(v).tolist() for k, v in result.champion.items()}
            )
        # The marker binds itself to its folder: it lists the sha256 of the files it
        # came with (a function of the configuration alone, as they are).
        marker = _json_bytes(
            {
                "format": FORMAT,
                "evalloc_version": __version__,
                "files": {name: _sha256(data) for name, data in sorted(payloads.items())},
            }
        )
        manifest: dict[str, dict[str, Any]] = {
            RUN_MARKER: {"sha256": _sha256(marker), "bytes": len(marker)}
        }
        for name, data in payloads.items():
            _write_synced(staging / name, data)
            entry: dict[str, Any] = {"sha256": _sha256(data), "bytes": len(data)}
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
        summary_bytes = _json_bytes(summary)
        _write_synced(staging / SUMMARY, summary_bytes)
        # The writing marker vouches for every file the folder may hold until the
        # write ends: the new bytes and the old ones (already proven evalloc's).
        writing: dict[str, set[str]] = {name: {v} for name, v in present.items()}
        for name, entry in manifest.items():
            writing.setdefault(name, set()).add(entry["sha256"])
        writing.setdefault(SUMMARY, set()).add(_sha256(summary_bytes))
        writing_marker = _json_bytes(
            {
                "format": FORMAT,
                "evalloc_version": __version__,
                "writing": {name: sorted(v) for name, v in sorted(writing.items())},
            }
        )
        _write_synced(staging / RUN_MARKER, writing_marker)
        _fsync_dir(staging)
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
    _fsync_dir(folder)
    (folder / SUMMARY).unlink(missing_ok=True)
    for stale in sorted(RUN_FILES - {RUN_MARKER, SUMMARY, *names}):
        (folder / stale).unlink(missing_ok=True)  # e.g. a champion.json the new run lacks
    for name in names:
        os.replace(staging / name, folder / name)
    # Every data file is now the new one, which the final marker lists: it can replace
    # the writing marker before the summary lands, so that the summary stays the last
    # step (a run whose summary is there is finished; nothing remains to be stopped).
    _finish_marker(folder, staging, marker)
    _fsync_dir(folder)  # the data files' and marker's names are durable before the summary's
    os.replace(staging / SUMMARY, folder / SUMMARY)
    _fsync_dir(folder)
    (staging / STAGING_STAMP).unlink()
    staging.rmdir()
    _fsync_dir(folder)


def _finish_marker(folder: Path, staging: Path, marker: bytes) -> None:
    """Replace the writing marker with the final one (whose bytes depend on the
    configuration alone, as every run file but the summary's timing does)."""
    _write_synced(staging / RUN_MARKER, marker)
    os.replace(staging / RUN_MARKER, folder / RUN_MARKER)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def remove_staging_debris(folder: Path) -> None:
    """Remove the temporary folders that killed writers left in a run folder; those of
    live processes, and any not provably evalloc's, are left. Call it holding the run
    folder's lock."""
    for entry in os.scandir(folder):
        if _staging_state(entry) == "dead":
            shutil.rmtree(entry.path, ignore_errors=True)


def _staging_state(entry: os.DirEntry[str]) -> str | None:
    """``"dead"`` or ``"alive"`` for an evalloc temporary folder, by whether its writer
    is alive; else None. An evalloc temporary folder is named as evalloc names them
    and either holds its stamp (naming that folder and that pid) and run files only,
    or is empty (a writer killed before its stamp was written or after it was
    removed: an empty folder holds nothing to lose)."""
    match = _STAGING.fullmatch(entry.name)
    if not match or not entry.is_dir(follow_symlinks=False):
        return None
    inside = list(os.scandir(entry.path))
    pid = int(match.group(1))
    if not inside:  # holds nothing to lose; its name and pid are evalloc's own pattern
        return "alive" if _alive(pid) else "dead"
    stamp = _json_data(Path(entry.path) / STAGING_STAMP)
    if not (
        stamp is not None
        and stamp.get("format") == STAGING_FORMAT
        and stamp.get("folder") == entry.name
        and stamp.get("pid") == pid
    ):
        return None
    names = RUN_FILES | {STAGING_STAMP}
    if not all(e.is_file(follow_symlinks=False) and e.name in names for e in inside):
        return None
    return "alive" if _alive(pid) else "dead"


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    tmp = path.parent / f"{TEMP_PREFIX}{path.name}-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        _write_synced(tmp, _json_bytes(data))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _fsync_dir(path.parent)


def _json_bytes(data: Any) -> bytes:
    # allow_nan=False: files stay strict JSON; NaNs are written as None by the callers.
    return (json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n").encode()


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def _csv_bytes(rows: list[dict[str, Any]]) -> bytes:
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_csv_value(row.get(c)) for c in columns])
    return buffer.getvalue().encode()


def _csv_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # shortest text that reads back to the same double
    return str(value)


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    """Make a rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------- reading


def verify_run(folder: Path, expected: RunConfig | None = None) -> StoredRun:
    """Check a run folder completely and return it.

    Args:
        folder: the run's folder.
        expected: when given, the folder must hold exactly this configuration.

    Returns:
        The verified run.

    Raises:
        CorruptRunError: saying what is missing or wrong.
    """
    folder = Path(folder)
    summary_path = folder / SUMMARY
    if not summary_path.is_file():
        raise CorruptRunError(f"{folder}: no {SUMMARY} (the run did not finish)")
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CorruptRunError(f"{summary_path}: unreadable ({err})") from None
    if not isinstance(summary, dict) or summary.get("format") != FORMAT:
        raise CorruptRunError(f"{summary_path}: not an {FORMAT} summary")
    files = summary.get("files")
    if not isinstance(files, dict) or any(name not in files for name in REQUIRED_FILES):
        raise CorruptRunError(f"{summary_path}: the manifest does not list {REQUIRED_FILES}")
    for name, entry in files.items():
        try:
            _verify_file(folder, name, entry)
        except OSError as err:  # vanished or unreadable while checking
            raise CorruptRunError(f"{folder / name}: unreadable ({err})") from None
    try:
        config = RunConfig.from_dict(json.loads((folder / CONFIG).read_text(encoding="utf-8")))
    except (OSError, ValueError, TypeError) as err:
        raise CorruptRunError(f"{folder / CONFIG}: not a run configuration ({err})") from None
    if summary.get("config_digest") != config.digest:
        raise CorruptRunError(f"{folder}: the summary belongs to another configuration")
    if expected is not None and config != expected:
        raise CorruptRunError(f"{folder}: holds {config}, expected {expected}")
    run = StoredRun(folder=folder, config=config, summary=summary)
    try:
        _verify_headline(run)
    except (OSError, ValueError) as err:
        if isinstance(err, CorruptRunError):
            raise
        raise CorruptRunError(f"{folder}: unreadable data ({err})") from None
    return run


def _verify_file(folder: Path, name: str, entry: Any) -> None:
    path = folder / name
    if not _manifest_entry(entry):
        raise CorruptRunError(
            f"{folder / SUMMARY}: bad manifest entry for {name} (needs a sha256 text and "
            f"a whole number of bytes, got {entry!r})"
        )
    if Path(name).name != name or not os.path.isfile(path) or os.path.islink(path):
        raise CorruptRunError(f"{path}: missing (or not a plain file)")
    size = path.stat().st_size
    if size != entry["bytes"]:
        raise CorruptRunError(
            f"{path}: {size:,} bytes, the manifest says {entry['bytes']:,} "
            f"({'shorter: truncated?' if size < entry['bytes'] else 'longer: appended to?'})"
        )
    if _file_sha256(path) != entry["sha256"]:
        raise CorruptRunError(f"{path}: sha256 differs from the manifest (altered or corrupt)")
    if name.endswith(".npy"):
        try:
            array = np.load(path, allow_pickle=False, mmap_mode="r")
        except ValueError as err:
            raise CorruptRunError(f"{path}: not a plain .npy array ({err})") from None
        if list(array.shape) != entry.get("shape") or str(array.dtype) != entry.get("dtype"):
            raise CorruptRunError(f"{path}: shape or dtype differs from the manifest")


def _verify_headline(run: StoredRun) -> None:
    """The summary's numbers must be those of the arrays, and the arrays the right size."""
    config, summary = run.config, run.summary
    files = summary["files"]
    if files["returns.npy"].get("shape") != [config.episodes] or files["choices.npy"].get(
        "shape"
    ) != [config.episodes]:
        raise CorruptRunError(f"{run.folder}: returns/choices are not {config.episodes} long")
    if files["champion_returns.npy"].get("shape") != [config.champion_episodes]:
        raise CorruptRunError(f"{run.folder}: champion returns have the wrong length")
    online = float(run.returns().mean())
    champion = run.champion_returns()
    champion_mean = float(champion.mean()) if champion.size else None
    if summary.get("episodes") != config.episodes or not _same(
        summary.get("online_mean_return"), online
    ):
        raise CorruptRunError(f"{run.folder}: the summary's on-line numbers differ from the data")
    if not _same(summary.get("champion_mean_return"), champion_mean):
        raise CorruptRunError(f"{run.folder}: the summary's champion score differs from the data")


def _same(a: Any, b: float | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return isinstance(a, (int, float)) and math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-9)


def _manifest_entry(entry: Any) -> bool:
    """A manifest entry as evalloc writes it: a sha256 text and an int byte count."""
    return (
        isinstance(entry, Mapping)
        and isinstance(entry.get("sha256"), str)
        and type(entry.get("bytes")) is int
    )


def find_runs(results: Path) -> tuple[list[StoredRun], list[tuple[Path, str]]]:
    """Every run folder under ``results`` (searched recursively), verified.

    Every folder holding a verified run is listed, copies included; a report counts each
    configuration once (:func:`distinct_runs`).

    Args:
        results: a results folder (or a single run folder).

    Returns:
        ``(runs, rejected)``: the verified runs sorted by folder, and for every folder
        that looks like a run (has a ``config.json`` or ``summary.json``) but fails
        verification, its path and the reason. Folders inside evalloc's temporary
        folders are skipped; links to folders are not followed.
    """
    results = Path(results)
    runs: list[StoredRun] = []
    rejected: list[tuple[Path, str]] = []
    patterns = (SUMMARY, CONFIG, RUN_MARKER)
    candidates = sorted({p.parent for pattern in patterns for p in results.rglob(pattern)})
    for folder in candidates:
        inside = folder.relative_to(results).parts
        if any(part.startswith((TEMP_PREFIX, TRASH_PREFIX)) for part in inside):
            continue
        try:
            runs.append(verify_run(folder))
        except CorruptRunError as err:
            rejected.append((folder, str(err)))
    return runs, rejected


def distinct_runs(
    runs: list[StoredRun], results: Path
) -> tuple[list[StoredRun], list[tuple[Path, Path]]]:
    """One run per configuration: a run's identity is its configuration.

    A copy of a run folder (a backup below the results folder, a grid written inside
    another) holds the same configuration and so the same run; counting it again would
    make one run look like two independent ones. Of the folders holding one
    configuration, the one a grid names (``results / config.folder_name``) is kept,
    else the shallowest (then the first by name).

    Returns:
        ``(kept, copies)``: the runs counted, in ``runs``' order, and for every copy
        left out, its folder and the folder counted in its place.
    """
    results = Path(results)
    chosen: dict[RunConfig, StoredRun] = {}

    def rank(run: StoredRun) -> tuple[int, int, str]:
        relative = run.folder.relative_to(results) if run.folder != results else Path()
        return (relative != Path(run.config.folder_name), len(relative.parts), str(relative))

    for run in runs:
        best = chosen.get(run.config)
        if best is None or rank(run) < rank(best):
            chosen[run.config] = run
    kept = [r for r in runs if chosen[r.config] is r]
    copies = [(r.folder, chosen[r.config].folder) for r in runs if chosen[r.config] is not r]
    return kept, copies


# -------------------------------------------------------------------------- ownership


def check_run_folder(folder: Path) -> dict[str, str]:
    """Raise :class:`NotOwnedError` unless evalloc may replace what is at ``folder``.

    Allowed: nothing there, an empty folder, or a folder whose every entry is provably
    evalloc's: its run marker (``.evalloc-run`` of the run format), run files whose
    bytes the folder's summary manifest or writing marker lists for their name (a
    finished run, or a write killed part-way), an evalloc ``summary.json`` that agrees
    with the files it lists, and evalloc's temporary folders (stamped with their name
    and writer). Refused: a file or a symbolic link at ``folder``, any other name, a
    link, and any run file whose bytes evalloc did not write (a checksum that does not
    match proves exactly that), which the message names. Touches nothing.

    Returns:
        The sha256 of every run file in the folder but the marker, by name.
    """
    folder = Path(folder)
    try:
        mode = os.lstat(folder).st_mode
    except FileNotFoundError:
        return {}
    if stat.S_ISLNK(mode):
        raise NotOwnedError(
            folder,
            f"{folder} is a symbolic link; evalloc writes a run only into a real folder "
            "(give the link's target, or another path)",
        )
    if not stat.S_ISDIR(mode):
        raise NotOwnedError(folder, f"{folder} is a file, not a run folder; evalloc leaves it")
    entries = sorted(os.scandir(folder), key=lambda e: e.name)
    files: list[os.DirEntry[str]] = []
    for entry in entries:
        if entry.is_file(follow_symlinks=False) and entry.name in RUN_FILES:
            files.append(entry)
        elif _staging_state(entry) is None:
            raise NotOwnedError(
                Path(entry.path),
                f"{entry.path} is not a file of an evalloc run, so evalloc will not replace "
                f"{folder}; move it away or choose another folder",
            )
    marker = _json_data(folder / RUN_MARKER)
    if os.path.lexists(folder / RUN_MARKER) and (marker is None or marker.get("format") != FORMAT):
        raise NotOwnedError(
            folder / RUN_MARKER,
            f"{folder / RUN_MARKER} is not a marker evalloc wrote, so evalloc will not "
            f"replace {folder}; move it away or choose another folder",
        )
    data = [e for e in files if e.name != RUN_MARKER]
    if not data:
        return {}
    try:
        run = verify_run(folder)
    except CorruptRunError as err:
        failure = str(err)
    else:  # a finished run: every file is the one its manifest lists
        listed = run.summary["files"]
        return {
            e.name: listed[e.name]["sha256"] if e.name in listed else _file_sha256(Path(e.path))
            for e in data
        }
    summary = _json_data(folder / SUMMARY)
    manifest = summary.get("files") if summary is not None else None
    if summary is None or summary.get("format") != FORMAT or not isinstance(manifest, Mapping):
        manifest = {}
    writing = _vouched(marker)
    if any(e.name == SUMMARY for e in data) and not manifest:
        if _file_sha256(folder / SUMMARY) not in writing.get(SUMMARY, ()):
            raise NotOwnedError(
                folder / SUMMARY,
                f"{folder / SUMMARY} is not a summary evalloc wrote ({failure}), so evalloc "
                f"will not replace it nor redo {folder}; move it away to have the run "
                "redone, or choose another folder",
            )
    if marker is None and not manifest:
        first = data[0]
        raise NotOwnedError(
            Path(first.path),
            f"{first.path} was not written by evalloc ({folder} has no {RUN_MARKER} marker "
            "and no evalloc summary.json), so evalloc will not replace it; choose another folder",
        )
    hashes: dict[str, str] = {}
    for entry in data:
        digest = _file_sha256(Path(entry.path))
        hashes[entry.name] = digest
        listed = manifest.get(entry.name)
        if digest in writing.get(entry.name, ()):
            continue
        if isinstance(listed, Mapping) and _manifest_entry(listed) and listed["sha256"] == digest:
            continue
        if entry.name == SUMMARY and manifest:
            continue  # judged below, against the files it lists
        raise NotOwnedError(
            Path(entry.path),
            f"{entry.path} is not the file evalloc wrote there (its bytes are not those "
            "the run's marker or manifest lists), so evalloc will not replace it nor redo "
            "the run; move it away to have the run redone, or choose another folder",
        )
    marker_path = folder / RUN_MARKER
    marker_sha = _file_sha256(marker_path) if marker is not None else None
    listed_present = all(
        name in hashes
        if name != RUN_MARKER
        else _manifest_entry(entry) and entry["sha256"] == marker_sha
        for name, entry in manifest.items()
    )
    summary_vouched = hashes.get(SUMMARY) in writing.get(SUMMARY, ())
    if SUMMARY in hashes and not summary_vouched and listed_present:
        # Every file the summary lists is there and is the one it lists, yet the run
        # does not verify: the summary's own numbers were changed, not by evalloc.
        raise NotOwnedError(
            folder / SUMMARY,
            f"{folder / SUMMARY} does not agree with the files it lists ({failure}), so "
            "evalloc did not write it as it is and will not replace it; move it away to "
            "have the run redone, or choose another folder",
        )
    return hashes


def _vouched(marker: dict[str, Any] | None) -> dict[str, set[str]]:
    """The sha256 a run marker vouches for, by file name: those of the files it was
    written with (``"files"``) and, while a write is under way, every file that write
    may leave (``"writing"``)."""
    out: dict[str, set[str]] = {}
    for key in ("files", "writing"):
        listed = marker.get(key) if marker is not None else None
        if not isinstance(listed, Mapping):
            continue
        for name, hashes in listed.items():
            values = [hashes] if isinstance(hashes, str) else hashes
            if isinstance(values, list):
                out.setdefault(name, set()).update(h for h in values if isinstance(h, str))
    return out


def refuse_inside_a_run(path: Path, what: str, include_self: bool = True) -> None:
    """Raise :class:`NotOwnedError` when ``path`` lies inside a run folder.

    A grid, a report or a run written inside a run folder would be found again by every
    report of the folders above it, and would block the run folder's own redo.

    Args:
        path: where evalloc would write.
        what: what it would write there ("a grid", "a report", "a run").
        include_self: whether ``path`` itself being a run folder is refused too.
    """
    path = Path(os.path.abspath(path))
    candidates = [path, *path.parents] if include_self else list(path.parents)
    for folder in candidates:
        if _is_run_folder(folder):
            where = "is" if folder == path else f"is inside {folder}, which is"
            raise NotOwnedError(
                folder,
                f"{path} {where} a run folder; evalloc writes {what} only outside run "
                "folders (so that no report counts a run twice); choose another folder",
            )


def _is_run_folder(folder: Path) -> bool:
    """Whether ``folder`` holds an evalloc run marker or an evalloc run summary."""
    return any(
        (data := _json_data(folder / name)) is not None and data.get("format") == FORMAT
        for name in (RUN_MARKER, SUMMARY)
    )


def check_results_folder(results: Path) -> None:
    """Raise unless ``results`` can hold a grid: new, empty, or evalloc's.

    A results folder is evalloc's when it holds the results marker or an evalloc
    ``grid.json``. A ``grid.json`` that is not evalloc's (a grid spec, say) is refused
    even then, since a grid rewrites that file. A symbolic link is refused (never
    followed to write), and so is a folder inside a run folder. Touches nothing.

    Raises:
        ValueError: when ``results`` is a file.
        NotOwnedError: naming the file that makes the folder someone else's.
    """
    results = Path(results)
    if os.path.islink(results):
        raise NotOwnedError(
            results,
            f"{results} is a symbolic link; evalloc writes a grid only into a real folder "
            "(give the link's target, or another path)",
        )
    refuse_inside_a_run(results, "a grid")
    if not results.exists():
        return
    if not results.is_dir():
        raise ValueError(f"results folder {results} is a file; give a folder path")
    entries = sorted(os.scandir(results), key=lambda e: e.name)
    if not entries:
        return
    grid_file = results / GRID_FILE
    grid_format = _json_format(grid_file)
    if os.path.lexists(grid_file) and grid_format != GRID_FORMAT:
        raise NotOwnedError(
            grid_file,
            f"{grid_file} is not a grid file evalloc wrote (a grid spec?), and a grid "
            "writes its own grid.json there; move it or choose another --out folder",
        )
    if _json_format(results / RESULTS_MARKER) != RESULTS_FORMAT and grid_format != GRID_FORMAT:
        first = entries[0]
        raise NotOwnedError(
            Path(first.path),
            f"{results} is not empty (it holds {first.name!r}) and is not an evalloc results "
            f"folder (no {RESULTS_MARKER}); give a new or empty folder, or one a grid wrote",
        )
    lock = results / LOCK_FILE
    if os.path.lexists(lock) and not stat.S_ISREG(os.lstat(lock).st_mode):
        raise NotOwnedError(
            lock, f"{lock} is not a plain file (a link?); evalloc will not open it to lock"
        )


def check_report_folder(out: Path) -> None:
    """Raise unless ``out`` can hold a report: new, empty, or marked ``.evalloc-report``.

    The marker alone proves a report folder evalloc's (a ``runs.csv`` with evalloc's
    header proves nothing: anyone can write one). The report's own files there must be
    plain files, never links; ``out`` must not be a link, nor lie inside a run folder.
    Touches nothing.

    Raises:
        ValueError: when ``out`` is a file.
        NotOwnedError: for a non-empty folder that is not evalloc's, a link, or a report
            file that is a link or a folder.
    """
    out = Path(out)
    if os.path.islink(out):
        raise NotOwnedError(
            out,
            f"{out} is a symbolic link; evalloc writes a report only into a real folder "
            "(give the link's target, or another path)",
        )
    refuse_inside_a_run(out, "a report")
    if os.path.exists(out) and not out.is_dir():
        raise ValueError(f"report folder {out} is a file; give a folder path")
    if not out.is_dir():
        return
    entries = sorted(os.scandir(out), key=lambda e: e.name)
    if entries and _json_format(out / REPORT_MARKER) != REPORT_FORMAT:
        raise NotOwnedError(
            Path(entries[0].path),
            f"{out} is not empty (it holds {entries[0].name!r}) and is not an evalloc "
            f"report folder (no {REPORT_MARKER}); give a new or empty --out folder",
        )
    targets = [out / "report.md", out / "runs.csv"]
    figures = out / "figures"
    if os.path.lexists(figures):
        if figures.is_symlink() or not figures.is_dir():
            raise NotOwnedError(figures, f"{figures} is not a folder evalloc wrote")
        targets += [Path(e.path) for e in os.scandir(figures) if e.name.endswith(".png")]
    for target in targets:
        if os.path.lexists(target) and (target.is_symlink() or not target.is_file()):
            raise NotOwnedError(
                target, f"{target} is a link or a folder; evalloc will not write through it"
            )


def default_report_folder(results: Path) -> Path:
    """``results / "report"``, the report folder of a results folder.

    Raises:
        NotOwnedError: when ``results`` is a run folder: a report inside it would block
            the run's redo and be found by every report above it; give ``--out``.
    """
    results = Path(results)
    if _is_run_folder(results):
        raise NotOwnedError(
            results,
            f"{results} is a run folder, and evalloc writes no report inside a run folder; "
            f"give the report its own folder with --out (e.g. --out {results}-report)",
        )
    return results / "report"


def prepare_report_folder(out: Path) -> None:
    """Make ``out`` a report folder evalloc may write into, or refuse before writing
    (:func:`check_report_folder`); new or empty folders get the report marker."""
    out = Path(out)
    check_report_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    _ensure_marker(out / REPORT_MARKER, REPORT_FORMAT)


def check_writable(path: Path, what: str = "--out") -> None:
    """Raise ``ValueError`` unless a folder can be created or written at ``path``.

    Probes the nearest existing folder on the way to ``path`` by writing a small
    anonymous temporary file there (never visible, gone when closed): a read-only file
    system, missing permission, a full disk or a file in the way fail here, before any
    work, rather than at the end of a run.
    """
    path = Path(path)
    probe = path
    while not os.path.lexists(probe) and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        if probe == path:
            kind = "a broken symbolic link" if probe.is_symlink() else "a file"
            raise ValueError(f"{path} is {kind}; {what} needs a folder")
        raise ValueError(f"{what} {path} is inside {probe}, which is a file; give a folder path")
    try:
        with tempfile.TemporaryFile(dir=probe) as f:
            f.write(bytes(4096))
            f.flush()
            os.fsync(f.fileno())
    except OSError as err:
        raise ValueError(
            f"cannot write into {probe} ({what} {path}): {err.strerror or err}"
        ) from None


def check_free_space(path: Path, needed: int, what: str) -> None:
    """Raise ``ValueError`` when the file system of ``path`` has less than ``needed`` bytes free."""
    probe = Path(path)
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if needed > free:
        raise ValueError(
            f"{what} need about {_size(needed)} of disk space in {path}, but only "
            f"{_size(free)} is free; free some space or choose another --out"
        )


def run_bytes(config: RunConfig) -> int:
    """About how many bytes a run folder of ``config`` takes on disk (an upper estimate)."""
    episodes = config.episodes
    return (
        12 * episodes  # returns (float64) and choices (int32)
        + 8 * config.champion_episodes
        + 120 * config.max_generations  # generations.csv and the timing in summary.json
        + 64 * 1024  # headers, config, summary, the champion's network
    )


def _size(n: float) -> str:
    for unit in ("bytes", "kB", "MB", "GB", "TB"):
        if n < 1000 or unit == "TB":
            return f"{n:,.0f} {unit}" if unit == "bytes" else f"{n:,.1f} {unit}"
        n /= 1000
    return f"{n:,.1f} PB"


def _json_data(path: Path) -> dict[str, Any] | None:
    """A JSON object from a plain file (not a link, at most 16 MB), or None."""
    try:
        info = os.lstat(path)
        if not stat.S_ISREG(info.st_mode) or info.st_size > 1 << 24:
            return None
        data = json.loads(Path(path).read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def _json_format(path: Path) -> str | None:
    """The ``"format"`` of a JSON file (a plain file, not a link), or None."""
    data = _json_data(path)
    fmt = data.get("format") if data is not None else None
    return fmt if isinstance(fmt, str) else None


def _ensure_marker(path: Path, fmt: str) -> None:
    """Create the marker ``path`` (exclusively) unless it is there."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return
    with os.fdopen(fd, "wb") as f:
        f.write(_json_bytes({"format": fmt, "evalloc_version": __version__}))
        f.flush()
        os.fsync(f.fileno())
    _fsync_dir(path.parent)


# ----------------------------------------------------------------------- grid folders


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
    results.mkdir(parents=True, exist_ok=True)
    _ensure_marker(results / RESULTS_MARKER, RESULTS_FORMAT)
    fd = _open_lock_file(results / LOCK_FILE)
    try:
        _lock(
            fd,
            f"another evalloc process is writing into {results}; wait for it or "
            "choose another --out folder",
        )
        for entry in sorted(os.scandir(results), key=lambda e: e.name):
            if _is_results_debris(entry):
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
    fds: list[int] = []
    try:
        for parent in Path(os.path.abspath(folder)).parents:
            if _json_format(parent / RESULTS_MARKER) == RESULTS_FORMAT:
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


_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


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


def _is_results_debris(entry: os.DirEntry[str]) -> bool:
    """The temporary ``grid.json`` (:func:`write_json_atomic`) of a killed grid: a plain
    file named ``.tmp-grid.json-<pid>-<8 hex>`` whose writer is gone, empty or an evalloc
    grid file so far. Nothing else in a results folder is ever deleted: evalloc cannot
    prove anything else there is its own debris."""
    match = _JSON_TEMP.fullmatch(entry.name)
    if not (entry.is_file(follow_symlinks=False) and match and match.group(1) == GRID_FILE):
        return False
    if _alive(int(match.group(2))):
        return False
    with open(entry.path, "rb") as f:
        head = f.read(64)
    return head == b"" or head.startswith(b'{\n  "format": "' + GRID_FORMAT.encode())
