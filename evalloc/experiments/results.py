"""Results as data: every verified run of a results folder as rows of a table.

:func:`load_results` reads the run folders of :mod:`evalloc.experiments.storage` (each
verified first: its hashes, sizes and headline numbers) and gives one row per run
with every configuration field, the summary's numbers and the code commit, as a
pandas ``DataFrame`` when pandas is installed (``pip install "evalloc[pandas]"``), else
as a list of dicts. ``table="generations"`` gives one row per run and generation (the
rows of each run's ``generations.csv``), and ``episodes=True`` adds each run's
per-episode arrays::

    from evalloc.experiments import load_results

    runs = load_results("results/mine")
    runs.groupby(["domain", "allocator"]).online_mean_return.mean()
    gens = load_results("results/mine", table="generations")
"""

from __future__ import annotations

import importlib.util
import json
import warnings
from dataclasses import fields
from pathlib import Path
from typing import Any

from evalloc.core.extras import require
from evalloc.experiments.config import RunConfig
from evalloc.experiments.storage import StoredRun, distinct_runs, find_runs

TABLES = ("runs", "generations")
#: The per-episode arrays ``episodes=True`` adds, by column name.
EPISODE_ARRAYS = ("returns", "choices", "champion_returns")
# Summary fields that are not one number per run: the manifest, the per-generation
# times (in the generations table instead).
_NOT_SCALAR = ("files", "generation_wall_seconds")


def load_results(
    folder: Path | str,
    *,
    table: str = "runs",
    episodes: bool = False,
    frame: bool | None = None,
) -> Any:
    """The runs of a results folder as a table.

    Args:
        folder: a results folder (every verified run folder below it) or one run folder.
        table: ``"runs"``: one row per run, with every field of its
            :class:`~evalloc.experiments.config.RunConfig` (``searcher_params`` and the
            other parameter fields as dicts, and also flattened as
            ``allocator_params.alpha`` and so on), ``folder``, and every number of its
            ``summary.json`` (``online_mean_return``, ``champion_mean_return``,
            ``episodes``, ``wall_seconds``, ``code_commit``, ...). ``"generations"``:
            one row per run and generation, the run's configuration fields beside the
            columns of its ``generations.csv`` (numbers parsed).
        episodes: with ``table="runs"``, add the columns ``returns`` (every on-line
            episode's return, in order), ``choices`` and ``champion_returns``, each a
            numpy array per run.
        frame: True: a pandas DataFrame (pandas must be installed); False: a list of
            dicts; None (default): a DataFrame when pandas is installed, else the list.

    Returns:
        The table: a ``pandas.DataFrame``, or a list of dicts with the same columns.

    Raises:
        ValueError: when ``folder`` is not a folder, holds no verified run, or an
            argument is not one of the allowed values.
        MissingExtraError: ``frame=True`` without pandas.

    Run folders that fail verification are left out with a warning naming them, never
    silently; so are copies of a run (a backup below ``folder``, say): each
    configuration is one row (:func:`~evalloc.experiments.storage.distinct_runs`).
    """
    if table not in TABLES:
        raise ValueError(f"table must be one of {', '.join(TABLES)}, got {table!r}")
    if not isinstance(episodes, bool) or (frame is not None and not isinstance(frame, bool)):
        raise ValueError(
            f"episodes must be True or False and frame True, False or None; got "
            f"episodes={episodes!r}, frame={frame!r}"
        )
    if episodes and table != "runs":
        raise ValueError("episodes=True adds per-episode arrays to the runs table only")
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"results folder {folder} does not exist or is not a folder")
    runs, rejected = find_runs(folder)
    if rejected:
        shown = "; ".join(f"{path}: {why}" for path, why in rejected[:3])
        more = f" (and {len(rejected) - 3} more)" if len(rejected) > 3 else ""
        warnings.warn(
            f"{len(rejected)} run folder(s) under {folder} failed verification and are "
            f"left out: {shown}{more}",
            stacklevel=2,
        )
    runs, copies = distinct_runs(runs, folder)
    if copies:
        shown = "; ".join(f"{copy} (a copy of {kept})" for copy, kept in copies[:3])
        more = f" (and {len(copies) - 3} more)" if len(copies) > 3 else ""
        warnings.warn(
            f"{len(copies)} run folder(s) under {folder} hold a run already counted from "
            f"another folder (a run's identity is its configuration) and are left out: "
            f"{shown}{more}",
            stacklevel=2,
        )
    if not runs:
        raise ValueError(f"no finished runs in {folder} (run `evalloc grid` first)")
    if table == "runs":
        rows = [run_row(run, folder, episodes) for run in runs]
    else:
        rows = [row for run in runs for row in _generation_rows(run, folder)]
    if frame is None:
        frame = importlib.util.find_spec("pandas") is not None
    if not frame:
        return rows
    pandas = require("pandas", "pandas", "load_results(..., frame=True)")
    return pandas.DataFrame.from_records(rows)


def _config_columns(run: StoredRun, root: Path) -> dict[str, Any]:
    config = run.config
    row: dict[str, Any] = {}
    for f in fields(RunConfig):
        value = getattr(config, f.name)
        if f.name.endswith("_params"):
            params = dict(value)
            row[f.name] = params
            for key, v in params.items():
                row[f"{f.name}.{key}"] = v
        else:
            row[f.name] = value
    row["folder"] = _relative(run.folder, root)
    return row


def run_row(run: StoredRun, root: Path, episodes: bool = False) -> dict[str, Any]:
    """One row of the runs table: what :func:`load_results` gives for ``run``.

    Args:
        run: a verified run.
        root: the results folder the row's ``folder`` is relative to.
        episodes: add the per-episode arrays (:data:`EPISODE_ARRAYS`).

    The report's ``runs.csv`` is written from these rows, so it and :func:`load_results`
    cannot disagree.
    """
    row = _config_columns(run, root)
    for key, value in run.summary.items():
        if key not in _NOT_SCALAR and not isinstance(value, (dict, list)):
            row[key] = value
    if episodes:
        row["returns"] = run.returns()
        row["choices"] = run.choices()
        row["champion_returns"] = run.champion_returns()
    return row


def _generation_rows(run: StoredRun, root: Path) -> list[dict[str, Any]]:
    base = _config_columns(run, root)
    walls = run.summary.get("generation_wall_seconds")
    rows = []
    for g, record in enumerate(run.generations()):
        row = dict(base)
        row.update({key: _number(value) for key, value in record.items()})
        if isinstance(walls, list) and g < len(walls) and "wall_seconds" not in record:
            row["wall_seconds"] = walls[g]
        rows.append(row)
    return rows


def _number(text: str) -> Any:
    """A CSV cell as the number it holds (int, float), a JSON list, or the text."""
    for parse in (int, float):
        try:
            return parse(text)
        except ValueError:
            pass
    if text.startswith("["):
        try:
            return json.loads(text)
        except ValueError:
            pass
    return text


def _relative(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix() or "."
    except ValueError:
        return path.as_posix()
