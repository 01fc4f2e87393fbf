"""Finding the runs under a results folder, and counting each configuration once."""

from __future__ import annotations

from pathlib import Path

from evalloc.experiments.config import RunConfig
from evalloc.experiments.storage.run_format import (
    CONFIG,
    RUN_MARKER,
    SUMMARY,
    TEMP_PREFIX,
    StoredRun,
)
from evalloc.experiments.storage.verify import CorruptRunError, verify_run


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
        if any(part.startswith(TEMP_PREFIX) for part in inside):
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
