"""Experiments: grids of on-line runs, backends, results on disk, statistics, the report.

- :mod:`.config` -- :class:`RunConfig`, one run fully described, and its folder name;
- :mod:`.grid` -- :class:`Grid` (domains x searchers x allocators x seeds),
  :func:`paper_protocol` and :func:`reduced_protocol`;
- :mod:`.execute` -- one run through the on-line loop (:func:`execute_run`);
- :mod:`.backends` -- serial, local processes, Ray (:func:`make_backend`);
- :mod:`.storage` -- run folders in open formats, atomic writes, verification;
- :mod:`.results` -- :func:`load_results`: the runs as a table (pandas when installed);
- :mod:`.runner` -- :func:`run_grid`, resumable;
- :mod:`.progress` -- progress bars (tqdm) with a plain-text fallback;
- :mod:`.statistics` -- moving average, cumulative reward, confidence intervals, t-tests;
- :mod:`.aggregate` -- runs grouped into methods with their curves;
- :mod:`.plots` -- the paper's Figures 4 and 5;
- :mod:`.report` -- the Markdown report and the paper's claims.

Example (in a script: the "processes" backend's workers import it again, so the grid
starts under the guard)::

    from evalloc.experiments import make_backend, paper_protocol, run_grid, write_report

    if __name__ == "__main__":
        grid = paper_protocol(runs=5, generations=20, episodes_per_generation=2000)
        run_grid(grid.configs(), "results/mine", backend=make_backend("processes"))
        write_report("results/mine")
"""

from evalloc.experiments.backends import (
    BACKENDS,
    ProcessBackend,
    RayBackend,
    RunFailedError,
    SerialBackend,
    make_backend,
)
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult, execute_run, validate_configs
from evalloc.experiments.grid import Component, Grid, paper_protocol, reduced_protocol
from evalloc.experiments.report import write_report
from evalloc.experiments.results import load_results
from evalloc.experiments.runner import GridOutcome, run_grid
from evalloc.experiments.storage import CorruptRunError, StoredRun, find_runs, verify_run

__all__ = [
    "BACKENDS",
    "Component",
    "CorruptRunError",
    "Grid",
    "GridOutcome",
    "ProcessBackend",
    "RayBackend",
    "RunConfig",
    "RunFailedError",
    "RunResult",
    "SerialBackend",
    "StoredRun",
    "execute_run",
    "find_runs",
    "load_results",
    "make_backend",
    "paper_protocol",
    "reduced_protocol",
    "run_grid",
    "validate_configs",
    "verify_run",
    "write_report",
]
