"""Crash-safe writes, and the clearing of what a killed write leaves behind.

A file is written under a temporary name, flushed to disk (``fsync``), moved into place
with ``os.replace`` and its folder synced, so that a process killed at any point leaves
either the old file or the new one, never half of one. Two kinds of temporary names
are evalloc's:

- ``.tmp-<writer pid>-<8 hex digits>/``, the folder a run is staged in inside its run
  folder, stamped with ``.evalloc-staging``, which names that folder and that pid;
- ``.tmp-<name>-<writer pid>-<8 hex digits>``, the temporary file of
  :func:`write_json_atomic` (a results folder's ``grid.json``).

Debris is removed only when it is provably evalloc's: its name is evalloc's pattern, its
stamp (if it holds anything) names it and its writer, and that writer is gone. Anything
else with a ``.tmp-`` name is left alone.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
from pathlib import Path
from typing import Any

from evalloc import __version__
from evalloc.experiments.storage.run_format import (
    GRID_FILE,
    GRID_FORMAT,
    RUN_FILES,
    STAGING_FORMAT,
    STAGING_STAMP,
    TEMP_PREFIX,
    json_bytes,
    read_json_object,
)

# Temporary folders inside a run folder: .tmp-<writer pid>-<8 hex digits>.
_STAGING = re.compile(r"\.tmp-(\d+)-[0-9a-f]{8}")
# The temporary file of write_json_atomic: .tmp-<name>-<pid>-<hex>.
_JSON_TEMP = re.compile(r"\.tmp-(.+)-(\d+)-[0-9a-f]{8}")


def write_synced(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` and flush it to disk."""
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def fsync_dir(path: Path) -> None:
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


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to ``path`` through a temporary file and ``os.replace``."""
    path = Path(path)
    tmp = path.parent / f"{TEMP_PREFIX}{path.name}-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        write_synced(tmp, json_bytes(data))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    fsync_dir(path.parent)


def ensure_marker(path: Path, fmt: str) -> None:
    """Create the marker ``path`` (exclusively) unless it is there."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return
    with os.fdopen(fd, "wb") as f:
        f.write(json_bytes({"format": fmt, "evalloc_version": __version__}))
        f.flush()
        os.fsync(f.fileno())
    fsync_dir(path.parent)


# -------------------------------------------------------------------- staging folders


def staging_name() -> str:
    """A new temporary folder's name for this process: ``.tmp-<pid>-<8 hex digits>``."""
    return f"{TEMP_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"


def staging_stamp(name: str) -> bytes:
    """The stamp of the temporary folder ``name`` written by this process."""
    return json_bytes({"format": STAGING_FORMAT, "folder": name, "pid": os.getpid()})


def remove_staging_debris(folder: Path) -> None:
    """Remove the temporary folders that killed writers left in a run folder; those of
    live processes, and any not provably evalloc's, are left. Call it holding the run
    folder's lock."""
    for entry in os.scandir(folder):
        if staging_state(entry) == "dead":
            shutil.rmtree(entry.path, ignore_errors=True)


def staging_state(entry: os.DirEntry[str]) -> str | None:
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
    stamp = read_json_object(Path(entry.path) / STAGING_STAMP)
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


def is_results_debris(entry: os.DirEntry[str]) -> bool:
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
