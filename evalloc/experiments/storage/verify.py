"""Verification: a run folder counts as a finished run only when every file its summary
lists is there with the sha256, size, shape and dtype listed, and the summary's headline
numbers are those of the arrays."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from evalloc.experiments.config import RunConfig
from evalloc.experiments.storage.run_format import (
    CONFIG,
    FORMAT,
    REQUIRED_FILES,
    SUMMARY,
    StoredRun,
    file_sha256,
    is_manifest_entry,
)


class CorruptRunError(ValueError):
    """A run folder that is missing, incomplete, altered or not the expected run."""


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
    if not is_manifest_entry(entry):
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
    if file_sha256(path) != entry["sha256"]:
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
