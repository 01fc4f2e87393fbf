"""Report folders: where ``evalloc report`` may write, and the columns of its ``runs.csv``.

A report folder is evalloc's only when it holds ``.evalloc-report`` (a ``runs.csv``
with evalloc's header proves nothing: anyone can write one).
"""

from __future__ import annotations

import os
from pathlib import Path

from evalloc.experiments.storage.crash_safe import ensure_marker
from evalloc.experiments.storage.ownership import (
    NotOwnedError,
    is_run_folder,
    refuse_inside_a_run,
    refuse_link,
)
from evalloc.experiments.storage.run_format import REPORT_FORMAT, REPORT_MARKER, json_format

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
    refuse_link(out, "a report")
    refuse_inside_a_run(out, "a report")
    if os.path.exists(out) and not out.is_dir():
        raise ValueError(f"report folder {out} is a file; give a folder path")
    if not out.is_dir():
        return
    entries = sorted(os.scandir(out), key=lambda e: e.name)
    if entries and json_format(out / REPORT_MARKER) != REPORT_FORMAT:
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
    if is_run_folder(results):
        raise NotOwnedError(
            results,
            f"{results} is a run folder, and evalloc writes no report inside a run folder; "
            f"give the report its own folder with --out (e.g. --out {results}-report)",
        )
    return results / "report"


def prepare_report_folder(out: Path) -> None:
    """Make ``out``, which :func:`check_report_folder` has accepted, a report folder:
    created if new, given the report marker if it has none."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ensure_marker(out / REPORT_MARKER, REPORT_FORMAT)
