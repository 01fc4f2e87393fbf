"""Results on disk: one folder per run, open formats, written atomically, verified on
read, and nothing replaced that evalloc cannot prove it wrote.

One idea a module, each building on those above it:

- :mod:`.run_format` -- what a run folder holds, the names of evalloc's files and
  markers, :class:`StoredRun`, and the bytes files are written as;
- :mod:`.crash_safe` -- writes a kill cannot leave half done (fsync, ``os.replace``,
  staging folders), and the clearing of a killed writer's debris;
- :mod:`.verify` -- :func:`verify_run`: a run is finished only when every byte checks out;
- :mod:`.finding` -- :func:`find_runs` under a results folder, :func:`distinct_runs`;
- :mod:`.ownership` -- the proof that a file or folder is evalloc's
  (:func:`check_run_folder`, :func:`check_results_folder`, :func:`refuse_inside_a_run`);
- :mod:`.report_folder` -- where a report may be written, and its ``runs.csv`` columns;
- :mod:`.locks` -- one lock discipline for every writer;
- :mod:`.space` -- whether a folder can be written and has room, before any episode;
- :mod:`.writing` -- :func:`write_run`, in an order a kill at any step cannot spoil;
- :mod:`.run_store` -- :class:`RunStore`, the one interface the runner uses, which makes
  each check of a command once.

Every name is re-exported here; import them from ``evalloc.experiments.storage``.
"""

from __future__ import annotations

from evalloc.experiments.storage.crash_safe import remove_staging_debris, write_json_atomic
from evalloc.experiments.storage.finding import distinct_runs, find_runs
from evalloc.experiments.storage.locks import locked_results, locked_run, run_folder_lock
from evalloc.experiments.storage.ownership import (
    NotOwnedError,
    check_results_folder,
    check_run_folder,
    refuse_inside_a_run,
)
from evalloc.experiments.storage.report_folder import (
    RUNS_CSV_COLUMNS,
    check_report_folder,
    default_report_folder,
    prepare_report_folder,
)
from evalloc.experiments.storage.run_format import (
    ARRAY_FILES,
    CONFIG,
    FORMAT,
    GRID_FILE,
    GRID_FORMAT,
    LOCK_FILE,
    REPORT_FORMAT,
    REPORT_MARKER,
    REQUIRED_FILES,
    RESULTS_FORMAT,
    RESULTS_MARKER,
    RUN_FILES,
    RUN_MARKER,
    STAGING_FORMAT,
    STAGING_STAMP,
    SUMMARY,
    TEMP_PREFIX,
    StoredRun,
)
from evalloc.experiments.storage.run_store import Found, RunStore
from evalloc.experiments.storage.space import check_free_space, check_writable, run_bytes
from evalloc.experiments.storage.verify import CorruptRunError, verify_run
from evalloc.experiments.storage.writing import write_run

__all__ = [
    "ARRAY_FILES",
    "CONFIG",
    "FORMAT",
    "GRID_FILE",
    "GRID_FORMAT",
    "LOCK_FILE",
    "REPORT_FORMAT",
    "REPORT_MARKER",
    "REQUIRED_FILES",
    "RESULTS_FORMAT",
    "RESULTS_MARKER",
    "RUNS_CSV_COLUMNS",
    "RUN_FILES",
    "RUN_MARKER",
    "STAGING_FORMAT",
    "STAGING_STAMP",
    "SUMMARY",
    "TEMP_PREFIX",
    "CorruptRunError",
    "Found",
    "NotOwnedError",
    "RunStore",
    "StoredRun",
    "check_free_space",
    "check_report_folder",
    "check_results_folder",
    "check_run_folder",
    "check_writable",
    "default_report_folder",
    "distinct_runs",
    "find_runs",
    "locked_results",
    "locked_run",
    "prepare_report_folder",
    "refuse_inside_a_run",
    "remove_staging_debris",
    "run_bytes",
    "run_folder_lock",
    "verify_run",
    "write_json_atomic",
    "write_run",
]
