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

Atomicity: a run is written into a temporary folder inside its folder, each file
flushed to disk, then moved into place file by file with ``os.replace``: the marker
first, ``summary.json`` last (the stale summary of a run being redone is removed before
any other file is replaced). A run counts as finished only when :func:`verify_run`
accepts it (every hash, size, shape and headline number checks out); anything else,
including a folder left half-written by a killed process or a file truncated or altered
afterwards, is treated as unfinished and redone, never silently used. Writing in place
(rather than renaming a whole folder) works for any folder the user names, the current
one or a mount point included.

Ownership: evalloc deletes or replaces only what it can prove it wrote. A run folder is
evalloc's when it holds the run marker (or, from before the marker, a ``summary.json`` of
the run format) and nothing but run files; a results folder when it holds
``.evalloc-results`` (or an evalloc ``grid.json``); a report folder when it holds
``.evalloc-report`` (or an evalloc ``runs.csv``). Anything else where evalloc would
write raises :class:`NotOwnedError` naming the file, before anything is touched.
Temporary debris (``.tmp-*``) is removed only when it is provably evalloc's and its
writer is gone; symbolic links are never followed to write or delete.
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
LOCK_FILE = ".lock"
GRID_FILE = "grid.json"
# The columns of a report's runs.csv; its header proves a folder is a report folder.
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
RUNS_CSV_HEADERS = (
    ",".join(RUNS_CSV_COLUMNS),
    # evalloc before 0.2 (reports had no marker then)
    "domain,method,searcher,allocator,seed,online_mean_return,champion_mean_return,"
    "wall_seconds,folder",
)

# Temporary folders inside a run folder: .tmp-<writer pid>-<8 hex digits>.
_STAGING = re.compile(r"\.tmp-(\d+)-[0-9a-f]{8}")
# Debris of earlier versions beside run folders: .tmp-<run>-<pid>-<hex>, .trash-<run>-<hex>.
_LEGACY_DEBRIS = re.compile(r"\.(?:tmp|trash)-.+-[0-9a-f]{8}")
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
    check_run_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    _remove_staging_debris(folder)
    staging = folder / f"{TEMP_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
    staging.mkdir()
    try:
        payloads: dict[str, bytes] = {
            RUN_MARKER: _json_bytes({"format": FORMAT, "evalloc_version": __version__}),
            CONFIG: _json_bytes(result.config.to_dict()),
        }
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
        manifest: dict[str, dict[str, Any]] = {}
        for name, data in payloads.items():
            _write_synced(staging / name, data)
            entry: dict[str, Any] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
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
            "files": manifest,
        }
        _write_synced(staging / SUMMARY, _json_bytes(summary))
        _fsync_dir(staging)
        _commit(staging, folder, list(payloads))
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)  # our own temporary folder
        raise
    return StoredRun(folder=folder, config=result.config, summary=summary)


def _commit(staging: Path, folder: Path, names: list[str]) -> None:
    """Move the staged files into ``folder``: the marker first, the summary last.

    Killed at any point, the folder holds the marker (so it stays provably evalloc's)
    and no summary that matches the files, so it is redone; never a mix that verifies.
    """
    os.replace(staging / RUN_MARKER, folder / RUN_MARKER)
    (folder / SUMMARY).unlink(missing_ok=True)
    for stale in sorted(RUN_FILES - {RUN_MARKER, SUMMARY, *names}):
        (folder / stale).unlink(missing_ok=True)  # e.g. a champion.json the new run lacks
    for name in names:
        if name != RUN_MARKER:
            os.replace(staging / name, folder / name)
    _fsync_dir(folder)  # the data files' names are durable before the summary's
    os.replace(staging / SUMMARY, folder / SUMMARY)
    staging.rmdir()
    _fsync_dir(folder)


def _remove_staging_debris(folder: Path) -> None:
    """Remove temporary folders that killed writers left in ``folder`` (already checked
    to be evalloc's); those of live processes are left alone."""
    for entry in os.scandir(folder):
        match = _STAGING.fullmatch(entry.name)
        if match and not _alive(int(match.group(1))):
            shutil.rmtree(entry.path, ignore_errors=True)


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
    if not isinstance(entry, Mapping) or "sha256" not in entry or "bytes" not in entry:
        raise CorruptRunError(f"{folder / SUMMARY}: bad manifest entry for {name}")
    if Path(name).name != name or not path.is_file():
        raise CorruptRunError(f"{path}: missing")
    if path.stat().st_size != entry["bytes"]:
        raise CorruptRunError(
            f"{path}: {path.stat().st_size} bytes, the manifest says {entry['bytes']} (truncated?)"
        )
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    if digest.hexdigest() != entry["sha256"]:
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


def find_runs(results: Path) -> tuple[list[StoredRun], list[tuple[Path, str]]]:
    """Every run folder under ``results`` (searched recursively), verified.

    Args:
        results: a results folder (or a single run folder).

    Returns:
        ``(runs, rejected)``: the verified runs sorted by folder, and for every folder
        that looks like a run (has a ``config.json`` or ``summary.json``) but fails
        verification, its path and the reason.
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


# -------------------------------------------------------------------------- ownership


def check_run_folder(folder: Path) -> None:
    """Raise :class:`NotOwnedError` unless evalloc may replace what is at ``folder``.

    Allowed: nothing there, an empty folder, a folder evalloc wrote (the run marker,
    or a ``summary.json`` of the run format) holding only run files and evalloc's
    temporary folders, or one holding only evalloc's temporary folders (a first write
    killed before its marker was in place). Refused: a file or a symbolic link at
    ``folder``, a folder without the marker (a ``config.json`` alone proves nothing),
    and any other file or folder inside, which the message names. Touches nothing.
    """
    folder = Path(folder)
    try:
        mode = os.lstat(folder).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISLNK(mode):
        raise NotOwnedError(
            folder,
            f"{folder} is a symbolic link; evalloc writes a run only into a real folder "
            "(give the link's target, or another path)",
        )
    if not stat.S_ISDIR(mode):
        raise NotOwnedError(folder, f"{folder} is a file, not a run folder; evalloc leaves it")
    entries = sorted(os.scandir(folder), key=lambda e: e.name)
    if not entries:
        return
    for entry in entries:
        if not _is_run_entry(entry):
            raise NotOwnedError(
                Path(entry.path),
                f"{entry.path} is not a file of an evalloc run, so evalloc will not replace "
                f"{folder}; move it away or choose another folder",
            )
    marked = _json_format(folder / RUN_MARKER) == FORMAT
    # A writer killed before its marker was in place leaves only its staging folders
    # (named .tmp-<pid>-<8 hex>, holding only run files): a first write, ours to redo.
    first_write = all(entry.is_dir(follow_symlinks=False) for entry in entries)
    if not (marked or first_write or _json_format(folder / SUMMARY) == FORMAT):
        first = entries[0]
        raise NotOwnedError(
            Path(first.path),
            f"{first.path} was not written by evalloc ({folder} has no {RUN_MARKER} marker "
            "and no evalloc summary.json), so evalloc will not replace it; choose another folder",
        )


def check_results_folder(results: Path) -> None:
    """Raise unless ``results`` can hold a grid: new, empty, or evalloc's.

    A results folder is evalloc's when it holds the results marker or an evalloc
    ``grid.json``. A ``grid.json`` that is not evalloc's (a grid spec, say) is refused
    even then, since a grid rewrites that file. Touches nothing.

    Raises:
        ValueError: when ``results`` is a file.
        NotOwnedError: naming the file that makes the folder someone else's.
    """
    results = Path(results)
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


def prepare_report_folder(out: Path) -> None:
    """Make ``out`` a report folder evalloc may write into, or refuse before writing.

    New or empty folders get the report marker; a folder with the marker (or an
    evalloc ``runs.csv``, from before the marker) is evalloc's. The report's own files
    there must be plain files, never links.

    Raises:
        ValueError: when ``out`` is a file.
        NotOwnedError: for a non-empty folder that is not evalloc's, or a report file
            that is a link or a folder.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"report folder {out} is a file; give a folder path")
    if out.is_dir():
        entries = sorted(os.scandir(out), key=lambda e: e.name)
        proven = (
            _json_format(out / REPORT_MARKER) == REPORT_FORMAT
            or _first_line(out / "runs.csv") in RUNS_CSV_HEADERS
        )
        if entries and not proven:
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


def _is_run_entry(entry: os.DirEntry[str]) -> bool:
    """A run file, or an evalloc temporary folder holding only run files."""
    if entry.is_file(follow_symlinks=False):
        return entry.name in RUN_FILES
    if entry.is_dir(follow_symlinks=False) and _STAGING.fullmatch(entry.name):
        return all(
            e.is_file(follow_symlinks=False) and e.name in RUN_FILES for e in os.scandir(entry)
        )
    return False


def _json_format(path: Path) -> str | None:
    """The ``"format"`` of a JSON file (a plain file, not a link), or None."""
    try:
        info = os.lstat(path)
        if not stat.S_ISREG(info.st_mode) or info.st_size > 1 << 24:
            return None
        data = json.loads(Path(path).read_bytes())
    except (OSError, ValueError):
        return None
    fmt = data.get("format") if isinstance(data, dict) else None
    return fmt if isinstance(fmt, str) else None


def _first_line(path: Path) -> str | None:
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
        with open(path, "rb") as f:
            return f.readline(4096).decode("utf-8", "replace").rstrip("\r\n")
    except OSError:
        return None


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
    SIGKILL), which keeps two grids from writing into one folder. Holding it, temporary
    debris that is provably evalloc's is removed; anything else is left alone.

    Raises:
        ValueError: when ``results`` is a file, or another grid holds the lock.
        NotOwnedError: when the folder is someone else's.
    """
    results = Path(results)
    check_results_folder(results)
    results.mkdir(parents=True, exist_ok=True)
    _ensure_marker(results / RESULTS_MARKER, RESULTS_FORMAT)
    handle = open(results / LOCK_FILE, "a+")
    try:
        try:
            import fcntl

            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # Windows: no flock; concurrent grids are the user's business
            pass
        except OSError:
            raise ValueError(
                f"another evalloc process is writing into {results}; wait for it or "
                "choose another --out folder"
            ) from None
        for entry in sorted(os.scandir(results), key=lambda e: e.name):
            if _is_results_debris(entry):
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path, ignore_errors=True)
                else:
                    os.unlink(entry.path)
        yield results
    finally:
        handle.close()


@contextmanager
def locked_run(folder: Path) -> Iterator[Path]:
    """Hold an exclusive lock on one run's folder (``evalloc run --out``), creating it.

    The lock is ``fcntl.flock`` on the folder itself, so it adds no file to the run and
    is released by the OS when the process dies. Two ``evalloc run`` commands on one
    folder cannot both write it.

    Raises:
        ValueError: when another evalloc process holds the lock.
        NotOwnedError: when ``folder`` is a file or a symbolic link (what is inside a
            real folder is the caller's to check: a finished run is kept as it is).
    """
    folder = Path(folder)
    if os.path.islink(folder) or (os.path.lexists(folder) and not folder.is_dir()):
        check_run_folder(folder)  # raises, saying what is there
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # Windows: no flock
            pass
        except OSError:
            raise ValueError(
                f"another evalloc process is writing the run in {folder}; wait for it or "
                "choose another --out folder"
            ) from None
        yield folder
    finally:
        os.close(fd)


def _is_results_debris(entry: os.DirEntry[str]) -> bool:
    """A temporary folder or file a killed evalloc grid left in its results folder.

    Folders: named as evalloc names them and empty, or holding only run files with the
    run marker or an evalloc summary. Files: the temporary ``grid.json`` of
    :func:`write_json_atomic`, empty or an evalloc grid file so far.
    """
    name = entry.name
    if not name.startswith((TEMP_PREFIX, TRASH_PREFIX)):
        return False
    if entry.is_dir(follow_symlinks=False):
        if not _LEGACY_DEBRIS.fullmatch(name):
            return False
        inside = list(os.scandir(entry))
        if not inside:
            return True
        folder = Path(entry.path)
        try:
            check_run_folder(folder)
        except NotOwnedError:
            return False
        return True
    match = _JSON_TEMP.fullmatch(name)
    if not (entry.is_file(follow_symlinks=False) and match and match.group(1) == GRID_FILE):
        return False
    with open(entry.path, "rb") as f:
        head = f.read(64)
    return head == b"" or head.startswith(b'{\n  "format": "' + GRID_FORMAT.encode())
