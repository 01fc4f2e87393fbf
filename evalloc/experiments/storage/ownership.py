"""Ownership: evalloc deletes or replaces only what it can prove it wrote, and the proof
is the bytes.

A file in a run folder is evalloc's when its sha256 is one the folder's marker (the data
files it came with, or while a write is under way every file that write may leave) or
its summary manifest lists for that name; ``summary.json`` when it is an evalloc summary
that agrees with the files it lists. A file that matches neither is not damage to
repair: it proves evalloc did not write it, so evalloc refuses (:class:`NotOwnedError`)
and moves nothing. A marker copied into another folder vouches for nothing there: it
lists the hashes of the files it was written with. A results folder is evalloc's when it
holds ``.evalloc-results`` (or an evalloc ``grid.json``); no run, grid or report is
written inside a run folder. Symbolic links are never followed to write or delete.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from evalloc.experiments.storage.crash_safe import staging_state
from evalloc.experiments.storage.run_format import (
    FORMAT,
    GRID_FILE,
    GRID_FORMAT,
    LOCK_FILE,
    RESULTS_FORMAT,
    RESULTS_MARKER,
    RUN_FILES,
    RUN_MARKER,
    SUMMARY,
    StoredRun,
    file_sha256,
    is_manifest_entry,
    json_format,
    read_json_object,
)
from evalloc.experiments.storage.verify import CorruptRunError, verify_run


class NotOwnedError(ValueError):
    """A file or folder evalloc did not write, where it would have to delete or replace it.

    Attributes:
        path: the offending file or folder.
    """

    def __init__(self, path: Path, message: str) -> None:
        super().__init__(message)
        self.path = Path(path)


def check_run_folder(
    folder: Path, verified: StoredRun | CorruptRunError | None = None
) -> dict[str, str]:
    """Raise :class:`NotOwnedError` unless evalloc may replace what is at ``folder``.

    Allowed: nothing there, an empty folder, or a folder whose every entry is provably
    evalloc's: its run marker (``.evalloc-run`` of the run format), run files whose
    bytes the folder's summary manifest or writing marker lists for their name (a
    finished run, or a write killed part-way), an evalloc ``summary.json`` that agrees
    with the files it lists, and evalloc's temporary folders (stamped with their name
    and writer). Refused: a file or a symbolic link at ``folder``, any other name, a
    link, and any run file whose bytes evalloc did not write (a checksum that does not
    match proves exactly that), which the message names. Touches nothing.

    Args:
        folder: the run folder evalloc would write.
        verified: what :func:`~evalloc.experiments.storage.verify.verify_run` said of
            ``folder`` (the run, or why it is not one) when the caller asked it already:
            it reads and checksums every file, so it is asked once (None: ask it here).

    Returns:
        The sha256 of every run file in the folder but the marker, by name.
    """
    folder = Path(folder)
    try:
        mode = os.lstat(folder).st_mode
    except FileNotFoundError:
        return {}
    if stat.S_ISLNK(mode):
        refuse_link(folder, "a run")
    if not stat.S_ISDIR(mode):
        raise NotOwnedError(folder, f"{folder} is a file, not a run folder; evalloc leaves it")
    entries = sorted(os.scandir(folder), key=lambda e: e.name)
    files: list[os.DirEntry[str]] = []
    for entry in entries:
        if entry.is_file(follow_symlinks=False) and entry.name in RUN_FILES:
            files.append(entry)
        elif staging_state(entry) is None:
            raise NotOwnedError(
                Path(entry.path),
                f"{entry.path} is not a file of an evalloc run, so evalloc will not replace "
                f"{folder}; move it away or choose another folder",
            )
    marker = read_json_object(folder / RUN_MARKER)
    if os.path.lexists(folder / RUN_MARKER) and (marker is None or marker.get("format") != FORMAT):
        raise NotOwnedError(
            folder / RUN_MARKER,
            f"{folder / RUN_MARKER} is not a marker evalloc wrote, so evalloc will not "
            f"replace {folder}; move it away or choose another folder",
        )
    data = [e for e in files if e.name != RUN_MARKER]
    if not data:
        return {}
    if verified is None:
        try:
            verified = verify_run(folder)
        except CorruptRunError as err:
            verified = err
    if isinstance(verified, CorruptRunError):
        failure = str(verified)
    else:  # a finished run: every file is the one its manifest lists
        run = verified
        listed = run.summary["files"]
        return {
            e.name: listed[e.name]["sha256"] if e.name in listed else file_sha256(Path(e.path))
            for e in data
        }
    summary = read_json_object(folder / SUMMARY)
    manifest = summary.get("files") if summary is not None else None
    if summary is None or summary.get("format") != FORMAT or not isinstance(manifest, Mapping):
        manifest = {}
    writing = _vouched(marker)
    if any(e.name == SUMMARY for e in data) and not manifest:
        if file_sha256(folder / SUMMARY) not in writing.get(SUMMARY, ()):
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
        digest = file_sha256(Path(entry.path))
        hashes[entry.name] = digest
        listed = manifest.get(entry.name)
        if digest in writing.get(entry.name, ()):
            continue
        if isinstance(listed, Mapping) and is_manifest_entry(listed) and listed["sha256"] == digest:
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
    marker_sha = file_sha256(marker_path) if marker is not None else None
    listed_present = all(
        name in hashes
        if name != RUN_MARKER
        else is_manifest_entry(entry) and entry["sha256"] == marker_sha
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


def refuse_link(path: Path, what: str) -> None:
    """Raise :class:`NotOwnedError` when ``path`` is a symbolic link: evalloc never
    writes through one (the link's target may be anyone's).

    Args:
        path: the folder evalloc would write.
        what: what it would write there ("a grid", "a report", "a run").
    """
    if os.path.islink(path):
        raise NotOwnedError(
            Path(path),
            f"{path} is a symbolic link; evalloc writes {what} only into a real folder "
            "(give the link's target, or another path)",
        )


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
        if is_run_folder(folder):
            where = "is" if folder == path else f"is inside {folder}, which is"
            raise NotOwnedError(
                folder,
                f"{path} {where} a run folder; evalloc writes {what} only outside run "
                "folders (so that no report counts a run twice); choose another folder",
            )


def is_run_folder(folder: Path) -> bool:
    """Whether ``folder`` holds an evalloc run marker or an evalloc run summary."""
    return any(
        (data := read_json_object(folder / name)) is not None and data.get("format") == FORMAT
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
    refuse_link(results, "a grid")
    refuse_inside_a_run(results, "a grid")
    if not results.exists():
        return
    if not results.is_dir():
        raise ValueError(f"results folder {results} is a file; give a folder path")
    entries = sorted(os.scandir(results), key=lambda e: e.name)
    if not entries:
        return
    grid_file = results / GRID_FILE
    grid_format = json_format(grid_file)
    if os.path.lexists(grid_file) and grid_format != GRID_FORMAT:
        raise NotOwnedError(
            grid_file,
            f"{grid_file} is not a grid file evalloc wrote (a grid spec?), and a grid "
            "writes its own grid.json there; move it or choose another --out folder",
        )
    if json_format(results / RESULTS_MARKER) != RESULTS_FORMAT and grid_format != GRID_FORMAT:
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
