"""The run format: what a run folder holds, the names of evalloc's files and markers, and
the bytes they are written as.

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
first file to land in a run folder: it is what proves the folder is evalloc's
(:mod:`~evalloc.experiments.storage.ownership`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evalloc.experiments.config import RunConfig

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
STAGING_STAMP = ".evalloc-staging"  # inside a temporary folder: names it and its writer
STAGING_FORMAT = "evalloc-staging/1"
LOCK_FILE = ".lock"
GRID_FILE = "grid.json"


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


# ------------------------------------------------------------------ bytes as written


def json_bytes(data: Any) -> bytes:
    """Canonical JSON: sorted keys, two-space indent, a final newline."""
    # allow_nan=False: files stay strict JSON; NaNs are written as None by the callers.
    return (json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n").encode()


def npy_bytes(array: np.ndarray) -> bytes:
    """A ``.npy`` file's bytes, without pickle."""
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def csv_bytes(rows: list[dict[str, Any]]) -> bytes:
    """CSV of ``rows``: the columns in order of first appearance, floats as ``repr``."""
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


def sha256(data: bytes) -> str:
    """The sha256 of ``data``, as hex."""
    return hashlib.sha256(data).hexdigest()


def file_sha256(path: Path) -> str:
    """The sha256 of a file's bytes, as hex (read in 1 MB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# ------------------------------------------------------------------ bytes as read back


def read_json_object(path: Path) -> dict[str, Any] | None:
    """A JSON object from a plain file (not a link, at most 16 MB), or None."""
    try:
        info = os.lstat(path)
        if not stat.S_ISREG(info.st_mode) or info.st_size > 1 << 24:
            return None
        data = json.loads(Path(path).read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def json_format(path: Path) -> str | None:
    """The ``"format"`` of a JSON file (a plain file, not a link), or None."""
    data = read_json_object(path)
    fmt = data.get("format") if data is not None else None
    return fmt if isinstance(fmt, str) else None


def is_manifest_entry(entry: Any) -> bool:
    """A manifest entry as evalloc writes it: a sha256 text and an int byte count."""
    return (
        isinstance(entry, Mapping)
        and isinstance(entry.get("sha256"), str)
        and type(entry.get("bytes")) is int
    )
