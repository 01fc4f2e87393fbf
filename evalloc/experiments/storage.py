"""Results on disk: one folder per run, open formats, written atomically, verified on read.

A run folder holds

=======================  ==========================================================
``config.json``          the :class:`~evalloc.experiments.config.RunConfig`
``returns.npy``          (G * e,) float64, every on-line episode's return, in order
``choices.npy``          (G * e,) int32, the candidate (index in its generation)
``champion_returns.npy`` (champion_episodes,) float64, the final champion's episodes
``generations.csv``      one row per generation (mean return, best estimate, ...)
``champion.json``        the champion network's arrays (when it is a Network)
``summary.json``         written last: the headline numbers, the timing, and a manifest
                         with the sha256, size, shape and dtype of every other file
=======================  ==========================================================

No file needs pickle: ``.npy`` files load with ``allow_pickle=False``. Every file but
the timing fields of ``summary.json`` is a function of the configuration alone, so the
same run gives byte-identical files on every backend.

Atomicity: a run is written into a temporary folder beside its final place, each file
flushed to disk, ``summary.json`` last, and the folder then renamed into place with
``os.replace``. A run counts as finished only when :func:`verify_run` accepts it (every
hash, size, shape and headline number checks out); anything else, including a folder
left half-written by some other tool or a file truncated or altered afterwards, is
treated as unfinished and redone, never silently used.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import secrets
import shutil
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evalloc import __version__
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult

FORMAT = "evalloc-run/1"
SUMMARY = "summary.json"
CONFIG = "config.json"
ARRAY_FILES = ("returns.npy", "choices.npy", "champion_returns.npy")
REQUIRED_FILES = (CONFIG, *ARRAY_FILES, "generations.csv")
TEMP_PREFIX = ".tmp-"
TRASH_PREFIX = ".trash-"
LOCK_FILE = ".lock"
GRID_FILE = "grid.json"


class CorruptRunError(ValueError):
    """A run folder that is missing, incomplete, altered or not the expected run."""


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
        with open(self.folder / "generations.csv", newline="") as f:
            return list(csv.DictReader(f))


# ----------------------------------------------------------------------------- writing


def write_run(result: RunResult, folder: Path) -> StoredRun:
    """Write a run's result atomically into ``folder``, replacing whatever was there.

    Args:
        result: what the run measured.
        folder: the run's folder (its parent is created if needed).

    Returns:
        The stored, verified run.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.parent / f"{TEMP_PREFIX}{folder.name}-{os.getpid()}-{secrets.token_hex(4)}"
    tmp.mkdir()
    try:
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
        manifest: dict[str, dict[str, Any]] = {}
        for name, data in payloads.items():
            _write_synced(tmp / name, data)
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
            "wall_seconds": result.wall_seconds,
            "generation_wall_seconds": result.generation_wall_seconds,
            "files": manifest,
        }
        _write_synced(tmp / SUMMARY, _json_bytes(summary))  # last: its presence means done
        _fsync_dir(tmp)
        _replace_folder(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return StoredRun(folder=folder, config=result.config, summary=summary)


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


def _replace_folder(tmp: Path, folder: Path) -> None:
    """Move ``tmp`` to ``folder``; an existing (stale) folder is moved aside first."""
    trash = None
    if folder.exists() or folder.is_symlink():
        trash = folder.parent / f"{TRASH_PREFIX}{folder.name}-{secrets.token_hex(4)}"
        os.replace(folder, trash)
    os.replace(tmp, folder)
    _fsync_dir(folder.parent)
    if trash is not None:
        if trash.is_dir() and not trash.is_symlink():
            shutil.rmtree(trash, ignore_errors=True)
        else:
            trash.unlink(missing_ok=True)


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
        summary = json.loads(summary_path.read_text())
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
        config = RunConfig.from_dict(json.loads((folder / CONFIG).read_text()))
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
    candidates = sorted({p.parent for pattern in (SUMMARY, CONFIG) for p in results.rglob(pattern)})
    for folder in candidates:
        if any(part.startswith((TEMP_PREFIX, TRASH_PREFIX)) for part in folder.parts):
            continue
        try:
            runs.append(verify_run(folder))
        except CorruptRunError as err:
            rejected.append((folder, str(err)))
    return runs, rejected


# ----------------------------------------------------------------------- grid folders


@contextmanager
def locked_results(results: Path) -> Iterator[Path]:
    """Hold an exclusive lock on a results folder and clear the debris of killed grids.

    The lock (``fcntl.flock`` on ``.lock``, released by the OS when a process dies,
    even by SIGKILL) keeps two grids from writing into one folder; holding it, any
    temporary folder left by an interrupted writer is stale and removed.

    Raises:
        ValueError: when ``results`` is a file, or another grid holds the lock.
    """
    results = Path(results)
    if results.exists() and not results.is_dir():
        raise ValueError(f"results folder {results} is a file; give a folder path")
    results.mkdir(parents=True, exist_ok=True)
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
        for debris in results.iterdir():
            if debris.name.startswith((TEMP_PREFIX, TRASH_PREFIX)):
                if debris.is_dir():
                    shutil.rmtree(debris, ignore_errors=True)
                else:
                    debris.unlink(missing_ok=True)
        yield results
    finally:
        handle.close()
