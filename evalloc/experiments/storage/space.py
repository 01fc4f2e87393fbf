"""Room to write: whether a folder can be written at all, and whether its file system
has the space a grid's unfinished runs will take, both checked before any episode."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from evalloc.experiments.config import RunConfig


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
