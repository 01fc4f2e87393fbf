"""What each ``evalloc`` command does: ``cmd_*`` take the parsed arguments, run or
report, print what they found and return the exit status; :data:`COMMANDS` maps the
command names to them.

The configurations come from :mod:`evalloc.cli.configs`; the process around a command
(signals, the exit statuses of errors, printing on any terminal) is
:mod:`evalloc.cli.shell`. Heavy modules are imported inside the commands, so that
``evalloc --help`` stays quick.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from evalloc import paper
from evalloc.cli.configs import UsageError, given_sizes, grid_from_args, run_from_args


def _out_folder(path: Path) -> Path:
    """``--out`` when it is neither a file nor a symbolic link; ``run_one`` and
    ``run_grid`` check that it can be written (once, before any episode)."""
    if path.is_symlink():
        raise UsageError(
            f"{path} is a symbolic link; evalloc never writes through a link: give the "
            "folder it points to, or another path"
        )
    if path.exists() and not path.is_dir():
        raise UsageError(f"{path} is a file; --out needs a folder")
    return path


def _check_report_target(results: Path) -> None:
    """The report folder a grid will write when done, checked before its first run."""
    from evalloc.experiments.storage import check_report_folder, default_report_folder

    check_report_folder(default_report_folder(results))


def _progress(args: argparse.Namespace) -> Any:
    from evalloc.experiments.progress import make_progress

    return make_progress(enabled=not args.no_progress)


def _backend(args: argparse.Namespace) -> Any:
    from evalloc.experiments.backends import make_backend

    if args.ray_address and args.backend != "ray":
        raise UsageError("--ray-address needs --backend ray")
    return make_backend(
        args.backend,
        workers=args.workers,
        ray_address=args.ray_address,
        ray_timeout=args.ray_timeout,
    )


def _require_plots() -> None:
    """A report needs matplotlib: say so before the grid, not after it."""
    from evalloc.core.extras import require

    require("matplotlib", "plots", "the report's figures")


def cmd_run(args: argparse.Namespace) -> int:
    """``evalloc run``: one configuration into its folder; prints its headline numbers."""
    from evalloc.experiments.backends import SerialBackend
    from evalloc.experiments.runner import run_one

    config = run_from_args(args)
    if args.episode_pool != "inline":
        from evalloc.runtime.workers import check_workers

        check_workers(args.episode_workers, args.episode_pool)
    out = _out_folder(args.out)
    outcome = run_one(
        config,
        out,
        backend=SerialBackend(episode_pool=args.episode_pool),
        progress=_progress(args),
        force=args.force,
    )
    if outcome.reused:
        print(f"evalloc: {out} already holds this finished run", file=sys.stderr)
    print(json.dumps(_headline(outcome.run.summary), indent=2))
    return 0


def _headline(summary: dict[str, Any]) -> dict[str, Any]:
    keys = ("online_mean_return", "champion_mean_return", "episodes", "wall_seconds")
    return {k: summary[k] for k in keys}


def _run_grid(grid: Any, out: Path, args: argparse.Namespace) -> Any:
    """Run ``grid`` into ``out`` (already checked by :func:`_out_folder`)."""
    from evalloc.experiments.runner import run_grid

    backend = _backend(args)
    configs = grid.configs()
    print(
        f"evalloc: {len(configs)} runs ({grid.episodes:,} on-line episodes) into {out}, "
        f"backend {backend.name} with {backend.workers} worker(s)",
        file=sys.stderr,
    )
    outcome = run_grid(configs, out, backend=backend, progress=_progress(args))
    print(
        f"evalloc: grid done in {_seconds(outcome.wall_seconds)} "
        f"({outcome.executed} runs executed, {outcome.reused} already finished)",
        file=sys.stderr,
    )
    return outcome


def _seconds(seconds: float) -> str:
    from evalloc.experiments.progress import format_seconds

    return f"{format_seconds(seconds)} ({seconds:.1f} s)"


def _print_table(runs: Sequence[Any]) -> None:
    from evalloc.experiments.aggregate import collect
    from evalloc.experiments.report import summary_table

    print(summary_table(collect(runs, curves=False)), end="")


def cmd_grid(args: argparse.Namespace) -> int:
    """``evalloc grid``: run (or resume) a grid, print its table, and its report with
    --report."""
    grid = grid_from_args(args)
    out = _out_folder(args.out)
    if args.report:
        _require_plots()
        _check_report_target(out)  # before the first run, not after the last
    outcome = _run_grid(grid, out, args)
    _print_table(outcome.runs)
    if args.report:
        _report(args.out, None)
    return 0


def _report(results: Path, out: Path | None) -> Any:
    from evalloc.experiments.report import write_report

    began = time.perf_counter()
    report = write_report(results, out)
    for folder, reason in report.rejected:
        print(f"evalloc: left out {folder}: {reason}", file=sys.stderr)
    for copy, kept in report.copies:
        print(
            f"evalloc: left out {copy}: a copy of the run in {kept} (counted once)", file=sys.stderr
        )
    print(f"report: {report.path}  ({time.perf_counter() - began:.1f} s)")
    for figure in report.figures:
        print(f"figure: {figure}")
    return report


def cmd_report(args: argparse.Namespace) -> int:
    """``evalloc report``: write the report of a results folder; print its table and
    which of the paper's claims held."""
    from evalloc.experiments.report import summary_table

    report = _report(args.results, args.out)
    print(summary_table(report.methods), end="")
    _print_claims(report.claims)
    return 0


def _print_claims(claims: Sequence[Any]) -> None:
    missing = [c for c in claims if c.status == "not tested" and c.evidence.startswith("no runs")]
    for c in claims:
        if c.status != "not tested":
            print(f"[{c.status}] {c.domain}/{c.searcher}: {c.text}")
        elif c not in missing:
            print(f"[not tested ({c.evidence})] {c.domain}/{c.searcher}: {c.text}")
    if missing:
        print(f"({len(missing)} of the paper's claims not tested: methods missing)")


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``evalloc reproduce``: the paper's experiment (reduced, or --full) and its report."""
    from evalloc.experiments.grid import paper_protocol
    from evalloc.experiments.report import summary_table

    began = time.perf_counter()
    preset = dict(paper.FULL if args.full else paper.REDUCED)
    preset.update(given_sizes(args))
    if args.runs is not None:
        preset["runs"] = args.runs
    grid = paper_protocol(searchers=args.searcher, **preset)
    out = args.out or Path("results/paper" if args.full else "results/reproduce")
    _require_plots()
    _out_folder(out)
    _check_report_target(out)  # before the first run, not after the last
    _run_grid(grid, out, args)
    report = _report(out, None)
    print(summary_table(report.methods), end="")
    _print_claims(report.claims)
    print(f"evalloc reproduce: {_seconds(time.perf_counter() - began)} in total")
    return 0


def cmd_warm_up(args: argparse.Namespace) -> int:
    """``evalloc warm-up``: compile every numba kernel now; print the CPU seconds."""
    from evalloc.warmup import warm_up

    seconds = warm_up(report=lambda what, cpu: print(f"{what}: {cpu:.1f} s CPU", flush=True))
    print(f"evalloc warm-up: {sum(seconds.values()):.1f} s CPU in total")
    return 0


#: The commands by name: :func:`evalloc.cli.shell.main` runs ``COMMANDS[args.command]``.
COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "run": cmd_run,
    "grid": cmd_grid,
    "report": cmd_report,
    "reproduce": cmd_reproduce,
    "warm-up": cmd_warm_up,
}
