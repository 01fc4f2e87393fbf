"""The ``evalloc`` command: run one configuration, a grid, the report, or the paper.

::

    evalloc run --domain mountain-car --searcher neat --allocator softmax --out runs/one
    evalloc grid --domain scheduling --allocator uniform ie --seeds 5 --out results/mine
    evalloc grid --spec grid.json --out results/mine --backend processes
    evalloc report results/mine
    evalloc reproduce             # the paper's experiment, reduced: a few minutes
    evalloc reproduce --full      # the paper's protocol (about an hour on 2 cores for NEAT)

Invalid arguments (an unknown name, a negative count, an output path that is a file)
and conditions of the machine (a folder evalloc did not write, a file system that is
read-only or full, too little memory, a missing optional extra, an unreachable Ray
cluster) end with status 2 and a one-line message, checked before the first episode
where they can be, never a traceback. Interrupted grids (Ctrl-C, SIGTERM, SIGKILL) keep
their finished runs: the same command again resumes.
"""

from __future__ import annotations

import argparse
import codecs
import json
import re
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from evalloc import paper
from evalloc.paper import SIZES as PAPER_SIZES

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


GRID_SPEC_EXAMPLE = """\
A --spec file, for example:

  {"domains": ["mountain-car", "scheduling"],
   "searchers": ["neat", {"name": "cma", "params": {"hidden": [8], "sigma0": 0.3}}],
   "allocators": ["uniform",
                  {"name": "softmax", "domain_params": {"mountain-car": {"tau": 50},
                                                        "scheduling": {"tau": 500}}}],
   "seeds": 10, "population": 100, "generations": 20,
   "episodes_per_generation": 2000, "champion_episodes": 1000}

"seeds" is a count (0..n-1) or a list; a component is a name (the paper's settings)
or {"name", "params", "domain_params"}; size flags given on the command line override
the file's. On the command line, --param values are numbers, true/false, none,
comma-separated lists (hidden=16,8) or text.
"""


class UsageError(ValueError):
    """An invalid command line the parser could not catch itself."""


# ---------------------------------------------------------------------- argument types


def _count(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


positive = _count(1)
non_negative = _count(0)


def folder_path(text: str) -> Path:
    """A path given on the command line; an empty one is refused (it would silently
    mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(
            "an empty path; give a folder (use . for the current folder)"
        )
    return Path(text)


folder_path.__name__ = "path"


def parse_value(text: str) -> Any:
    """A parameter value: int, float, bool, none, a comma-separated list, or the text."""
    if "," in text:
        return tuple(parse_value(part) for part in text.split(",") if part)
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        pass
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    return text


def parse_assignment(text: str) -> tuple[str | None, str, Any]:
    """``[component.]key=value`` -> ``(component or None, key, value)``."""
    if "=" not in text:
        raise UsageError(f"parameters are key=value (or component.key=value), got {text!r}")
    key, value = text.split("=", 1)
    component, _, key = key.rpartition(".")
    if not key:
        raise UsageError(f"a parameter needs a name before '=', got {text!r}")
    return (component or None), key, parse_value(value)


# ---------------------------------------------------------------------------- parser


SIZE_FLAGS = {
    "population": ("--population", positive, "candidates per generation"),
    "generations": ("--generations", positive, "generations per run"),
    "episodes_per_generation": (
        "--episodes-per-generation",
        positive,
        "episodes (the evaluation budget) per generation",
    ),
    "champion_episodes": (
        "--champion-episodes",
        non_negative,
        "further episodes scoring the final champion, 0 to skip",
    ),
}


def _add_sizes(
    parser: argparse.ArgumentParser,
    defaults: Mapping[str, int | None],
    default_text: Mapping[str, str] | None = None,
) -> None:
    """The four size flags; ``default_text`` describes defaults decided later."""
    for key, (flag, kind, text) in SIZE_FLAGS.items():
        value = defaults.get(key)
        if value is not None:
            note = f"{value:,}"
        elif default_text is not None:
            note = default_text[key]
        else:
            note = f"the paper's, {PAPER_SIZES[key]:,}"
        parser.add_argument(
            flag, type=kind, metavar="N", default=value, help=f"{text} (default {note})"
        )


def _add_execution(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--backend",
        choices=("serial", "processes", "ray"),
        default="processes",
        help="where runs execute: in this process, in local worker processes (default), "
        "or on Ray (a local instance, or the cluster given by --ray-address); every "
        "backend gives the same numbers",
    )
    parser.add_argument(
        "--workers",
        type=positive,
        metavar="N",
        default=None,
        help="worker processes or local Ray CPUs (default: all cores)",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="address of a running Ray cluster (e.g. 'auto' or 'ray://host:10001'); "
        "with --backend ray and no address a local instance is started",
    )
    parser.add_argument(
        "--ray-timeout",
        type=_seconds_value,
        metavar="SECONDS",
        default=30.0,
        help="give up connecting to the --ray-address cluster after this long (default 30)",
    )
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bars (by default: runs and generations, with time left, on stderr)",
    )


def _add_budget(parser: argparse.ArgumentParser) -> None:
    """--budget and --total-episodes: how a run's episodes are divided into generations."""
    parser.add_argument(
        "--budget",
        choices=("fixed", "adaptive"),
        default=None,
        help="fixed (default, the paper's protocol): every generation gets "
        "--episodes-per-generation; adaptive: --total-episodes in all, each generation "
        "ended by a rule (docs/design.md), --episodes-per-generation its cap, the "
        "generations decided by the rule (do not give --generations)",
    )
    parser.add_argument(
        "--total-episodes",
        type=positive,
        metavar="N",
        default=None,
        help="on-line episodes per run: required with --budget adaptive; with the fixed "
        "budget it gives the generations (N / --episodes-per-generation)",
    )


def _budget(args: argparse.Namespace) -> dict[str, Any]:
    """The RunConfig fields of :func:`_add_budget`'s flags, only those given."""
    given = {"budget": args.budget, "total_episodes": args.total_episodes}
    return {k: v for k, v in given.items() if v is not None}


def _add_options(parser: argparse.ArgumentParser, per_component: bool) -> None:
    """The run options beyond the paper: a prior across generations, episode workers."""
    from evalloc.priors import PRIORS

    parser.add_argument(
        "--prior",
        default=None,
        choices=sorted(PRIORS),
        help="a prior carried across generations (lineage: NEAT children inherit their "
        "parents' estimates; kernel: CMA-ES/ES candidates a kernel regression on the last "
        "generation); for the allocators beyond the paper, which read it",
    )
    parser.add_argument(
        "--prior-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a parameter of the prior hook, e.g. --prior-param heritability=0.3 (repeatable)",
    )
    parser.add_argument(
        "--episode-workers",
        type=positive,
        metavar="N",
        default=1,
        help="episodes in flight within a generation (default 1, the paper's loop): the "
        "allocator chooses with N - 1 picks pending, as with N parallel workers"
        + ("; every run of the grid" if per_component else ""),
    )


def _options(args: argparse.Namespace) -> dict[str, Any]:
    """The RunConfig fields of the options of :func:`_add_options`."""
    prior_params: dict[str, Any] = {}
    for component, key, value in map(parse_assignment, args.prior_param):
        if component is not None:
            raise UsageError(f"--prior-param {component}.{key}: give KEY=VALUE")
        prior_params[key] = value
    if prior_params and args.prior is None:
        raise UsageError("--prior-param needs --prior NAME")
    return {
        "prior": args.prior,
        "prior_params": prior_params,
        "episode_workers": args.episode_workers,
    }


def _seconds_value(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


def _paper_settings() -> str:
    """The paper's allocator settings in words, from :mod:`evalloc.paper`: "epsilon
    0.25; tau 50 in mountain-car, 500 in scheduling; alpha 20"."""
    parts = []
    for allocator in paper.ALLOCATORS:
        values: dict[str, dict[str, Any]] = {}
        for domain, params in paper.SETTINGS.get(allocator, {}).items():
            for key, value in params.items():
                values.setdefault(key, {})[domain] = value
        for key, by_domain in values.items():
            if len(set(by_domain.values())) == 1:
                parts.append(f"{key} {next(iter(by_domain.values())):g}")
            else:
                parts.append(f"{key} " + ", ".join(f"{v:g} in {d}" for d, v in by_domain.items()))
    return "; ".join(parts)


def build_parser() -> argparse.ArgumentParser:
    """The ``evalloc`` argument parser."""
    from evalloc import __version__

    REDUCED = paper.REDUCED

    parser = argparse.ArgumentParser(
        prog="evalloc",
        description="On-line evaluation allocation for noisy policy search "
        "(Whiteson and Stone, GECCO 2006): run experiments, grids and the paper's report.",
        epilog="Run 'evalloc COMMAND --help' for the options of each command.",
    )
    parser.add_argument("--version", action="version", version=f"evalloc {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = commands.add_parser(
        "run",
        help="run one configuration and write its results folder",
        description="Run one on-line configuration (one searcher, one allocator, one "
        "domain, one seed) and write DIR/summary.json (online_mean_return, "
        "champion_mean_return, episodes, wall_seconds) beside the episode records "
        "(returns.npy, choices.npy, champion_returns.npy, generations.csv). Allocator "
        f"parameters default to the paper's setting for the domain ({_paper_settings()}).",
    )
    run.add_argument("--domain", required=True, help="mountain-car or scheduling")
    run.add_argument(
        "--searcher", default=paper.SEARCHER, help=f"{paper.SEARCHER} (default), cma, es or pgpe"
    )
    run.add_argument(
        "--allocator",
        required=True,
        help="uniform, egreedy, softmax, ie, or another registered name",
    )
    run.add_argument(
        "--param",
        "--allocator-param",  # named like --searcher-param and --prior-param
        dest="param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an allocator parameter, e.g. --param tau=50 (repeatable; also --allocator-param)",
    )
    run.add_argument(
        "--searcher-param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a searcher parameter (repeatable)",
    )
    run.add_argument(
        "--seed", type=non_negative, metavar="N", default=0, help="the run's seed (default 0)"
    )
    # --generations: the paper's 100 unless given (None lets --budget adaptive refuse it).
    _add_sizes(run, {**PAPER_SIZES, "generations": None})
    _add_budget(run)
    _add_options(run, per_component=False)
    run.add_argument(
        "--episode-pool",
        default="inline",
        choices=("inline", "threads", "processes", "ray"),
        help="where --episode-workers run their episodes: inline (default) simulates "
        "them in this process; threads, processes or ray start real workers. The "
        "numbers are the same",
    )
    run.add_argument(
        "--out", required=True, type=folder_path, metavar="DIR", help="the run's folder"
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="replace DIR when it holds a finished run of another configuration",
    )
    run.add_argument("--no-progress", action="store_true", help="no progress bar")

    grid = commands.add_parser(
        "grid",
        help="run a grid of configurations (resumable)",
        description="Run every combination of domains x searchers x allocators x seeds, "
        "one folder per run under --out. Runs already finished there are kept; an "
        "interrupted grid resumes where it stopped. Give the grid as flags or as a JSON "
        "file (--spec; see evalloc.experiments.grid). Allocators without --param get the "
        "paper's setting for each domain.",
        epilog=GRID_SPEC_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    grid.add_argument(
        "--spec",
        type=folder_path,
        default=None,
        help="a JSON grid file (instead of the flags below)",
    )
    grid.add_argument("--domain", nargs="+", default=None, help="domains (default: both)")
    grid.add_argument(
        "--searcher", nargs="+", default=None, help=f"searchers (default: {paper.SEARCHER})"
    )
    grid.add_argument(
        "--allocator",
        nargs="+",
        default=None,
        help=f"allocators (default: {' '.join(paper.ALLOCATORS)})",
    )
    grid.add_argument(
        "--param",
        "--allocator-param",
        dest="param",
        action="append",
        default=[],
        metavar="ALLOCATOR.KEY=VALUE",
        help="an allocator parameter for every domain, e.g. --param softmax.tau=100 "
        "(repeatable; also --allocator-param)",
    )
    grid.add_argument(
        "--searcher-param",
        action="append",
        default=[],
        metavar="SEARCHER.KEY=VALUE",
        help="a searcher parameter for every domain (repeatable)",
    )
    grid.add_argument(
        "--seeds",
        type=positive,
        metavar="N",
        default=None,
        help=f"runs per method: seeds 0..N-1 (default {paper.RUNS})",
    )
    _add_sizes(grid, {})
    _add_budget(grid)
    _add_options(grid, per_component=True)
    grid.add_argument(
        "--out", required=True, type=folder_path, metavar="DIR", help="the results folder"
    )
    grid.add_argument(
        "--report", action="store_true", help="write the report (DIR/report) when done"
    )
    _add_execution(grid)

    report = commands.add_parser(
        "report",
        help="figures, tables and t-tests from a results folder",
        description="Draw the paper's Figures 4 and 5 per domain (PNG), tabulate on-line "
        "reward and champion scores with 95%% confidence intervals beside the paper's "
        "numbers, run pairwise Student's t-tests, and state which of the paper's claims "
        "held, into a Markdown report.",
    )
    report.add_argument("results", type=folder_path, help="a results folder")
    report.add_argument(
        "--out", type=folder_path, default=None, help="the report folder (default RESULTS/report)"
    )

    reproduce = commands.add_parser(
        "reproduce",
        help="run the paper's experiment and write its report",
        description="Run the paper's experiment (NEAT with the uniform, epsilon-greedy, "
        "softmax and interval-estimation allocators in both domains) and write the "
        "report. Without arguments: a reduced protocol that finishes in a few minutes "
        "on two cores and still shows the paper's effect; --full: the paper's protocol "
        f"({paper.GENERATIONS} generations x {paper.EPISODES_PER_GENERATION:,} episodes x "
        f"{paper.RUNS} runs x {len(paper.ALLOCATORS)} allocators x {len(paper.DOMAINS)} "
        "domains). The "
        f"reduced protocol: population {REDUCED['population']}, {REDUCED['generations']} "
        f"generations x {REDUCED['episodes_per_generation']:,} episodes, {REDUCED['runs']} "
        "runs per method. The size flags below override either preset. Resumable: run "
        "it again after an interruption.",
    )
    reproduce.add_argument("--full", action="store_true", help="the paper's full protocol")
    reproduce.add_argument(
        "--out",
        type=folder_path,
        default=None,
        help="the results folder (default results/reproduce, or results/paper with --full)",
    )
    reproduce.add_argument(
        "--searcher",
        nargs="+",
        default=[paper.SEARCHER],
        help=f"searchers to run the protocol with (default: {paper.SEARCHER}, as the paper)",
    )
    reproduce.add_argument(
        "--runs",
        type=positive,
        metavar="N",
        default=None,
        help=f"runs (seeds) per method (default {REDUCED['runs']}, or {paper.RUNS} with --full)",
    )
    _add_sizes(
        reproduce,
        {},
        {
            key: f"{REDUCED[key]:,}"
            + ("" if REDUCED[key] == PAPER_SIZES[key] else f", or {PAPER_SIZES[key]:,} with --full")
            for key in PAPER_SIZES
        },
    )
    _add_execution(reproduce)

    commands.add_parser(
        "warm-up",
        help="compile the numba kernels now, so that no run pays for it",
        description="Run every compiled kernel (both domains' episodes, the network "
        "forward pass, every allocator's rule) once on a tiny input. numba caches what "
        "it compiles on disk: the first process after an install otherwise spends "
        "several seconds of CPU compiling; later ones load the kernels in a fraction of "
        "that. Prints the CPU seconds per part.",
    )
    return parser


# ---------------------------------------------------------------------------- commands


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
    from evalloc.experiments.backends import SerialBackend
    from evalloc.experiments.config import RunConfig, freeze_params
    from evalloc.experiments.runner import run_one

    # The paper's settings as a grid records them, so that this run and the same run of
    # a grid have one identity (one folder): NEAT's are applied by make_searcher.
    allocator_params = paper.recorded_settings(args.allocator, args.domain)
    for component, key, value in map(parse_assignment, args.param):
        if component not in (None, args.allocator):
            raise UsageError(f"--param {component}.{key}: this run's allocator is {args.allocator}")
        allocator_params[key] = value
    searcher_params = paper.recorded_settings(args.searcher, args.domain)
    for component, key, value in map(parse_assignment, args.searcher_param):
        if component not in (None, args.searcher):
            raise UsageError(
                f"--searcher-param {component}.{key}: this run's searcher is {args.searcher}"
            )
        searcher_params[key] = value
    options = _options(args)
    config = RunConfig(
        domain=args.domain,
        searcher=args.searcher,
        allocator=args.allocator,
        seed=args.seed,
        population=args.population,
        generations=args.generations,
        episodes_per_generation=args.episodes_per_generation,
        champion_episodes=args.champion_episodes,
        searcher_params=freeze_params(searcher_params, args.searcher),
        allocator_params=freeze_params(allocator_params, args.allocator),
        prior=options["prior"],
        prior_params=freeze_params(options["prior_params"], "prior"),
        episode_workers=options["episode_workers"],
        **_budget(args),
    )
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


def _grid_from_args(args: argparse.Namespace) -> Any:
    from evalloc.experiments.config import freeze_params
    from evalloc.experiments.grid import Component, Grid, seed_list

    sizes = {
        "population": args.population,
        "generations": args.generations,
        "episodes_per_generation": args.episodes_per_generation,
        "champion_episodes": args.champion_episodes,
    }
    given = {k: v for k, v in sizes.items() if v is not None}
    if args.spec is not None:
        if (
            args.domain
            or args.searcher
            or args.allocator
            or args.param
            or args.searcher_param
            or args.seeds
        ):
            raise UsageError("--spec describes the whole grid; give sizes only (or drop --spec)")
        try:
            data = json.loads(Path(args.spec).read_text())
        except OSError as err:
            raise UsageError(f"cannot read --spec {args.spec}: {err.strerror}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise UsageError(f"--spec {args.spec} is not valid JSON: {err}") from None
        except RecursionError:
            raise UsageError(
                f"--spec {args.spec} is nested too deeply to read (a grid spec is an "
                "object of lists and objects a few levels deep)"
            ) from None
        if isinstance(data, dict):
            set_options = {k: v for k, v in _options(args).items() if v not in (None, {}, 1)}
            data = {**data, **given, **set_options, **_budget(args)}
        return Grid.from_dict(data)
    domains = tuple(args.domain or paper.DOMAINS)
    searchers = list(args.searcher or [paper.SEARCHER])
    allocators = list(args.allocator or paper.ALLOCATORS)

    def components(names: list[str], assignments: list[str], flag: str) -> tuple[Component, ...]:
        overrides: dict[str, dict[str, Any]] = {n: {} for n in names}
        for component, key, value in map(parse_assignment, assignments):
            if component is None:
                if len(names) != 1:
                    raise UsageError(f"{flag} {key}=...: say which one, e.g. {names[0]}.{key}=...")
                component = names[0]
            if component not in overrides:
                raise UsageError(
                    f"{flag} {component}.{key}: {component} is not in this grid "
                    f"({', '.join(names)})"
                )
            overrides[component][key] = value
        return tuple(
            Component(
                n,
                domain_params=tuple((d, freeze_params(overrides[n], n)) for d in domains),
            )
            for n in names
        )

    return Grid(
        domains=domains,
        searchers=components(searchers, args.searcher_param, "--searcher-param"),
        allocators=components(allocators, args.param, "--param"),
        seeds=seed_list(args.seeds or paper.RUNS),
        **{k: given.get(k, v) for k, v in PAPER_SIZES.items() if k != "generations"},
        generations=given.get("generations"),  # None: the paper's 100, or the rule's
        **_options(args),
        **_budget(args),
    )


def _run_grid(grid: Any, out: Path, args: argparse.Namespace) -> Any:
    from evalloc.experiments.runner import run_grid

    out = _out_folder(out)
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
    grid = _grid_from_args(args)
    if args.report:
        _require_plots()
        _out_folder(args.out)
        _check_report_target(args.out)  # before the first run, not after the last
    outcome = _run_grid(grid, args.out, args)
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
    from evalloc.experiments.grid import paper_protocol
    from evalloc.experiments.report import summary_table

    began = time.perf_counter()
    preset = dict(paper.FULL if args.full else paper.REDUCED)
    sizes = {
        "runs": args.runs,
        "population": args.population,
        "generations": args.generations,
        "episodes_per_generation": args.episodes_per_generation,
        "champion_episodes": args.champion_episodes,
    }
    preset.update({k: v for k, v in sizes.items() if v is not None})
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
    from evalloc.warmup import warm_up

    seconds = warm_up(report=lambda what, cpu: print(f"{what}: {cpu:.1f} s CPU", flush=True))
    print(f"evalloc warm-up: {sum(seconds.values()):.1f} s CPU in total")
    return 0


COMMANDS = {
    "run": cmd_run,
    "grid": cmd_grid,
    "report": cmd_report,
    "reproduce": cmd_reproduce,
    "warm-up": cmd_warm_up,
}


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: stop the runs, keep the finished ones, exit."""


_STOPPED_BY: list[int] = []  # the SIGTERMs received while a command ran


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into :class:`Terminated` (a KeyboardInterrupt) while a command runs,
    so that it stops as cleanly as Ctrl-C: workers stopped, finished runs kept."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # let the clean-up finish
        _STOPPED_BY.append(signum)  # Ray's waits re-raise it as a plain KeyboardInterrupt
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# What stands in for the report's symbols on a terminal that cannot show them.
_PLAIN = {
    "\u00b1": "+-",  # plus-minus
    "\u2248": "~",  # almost equal
    "\u03b5": "eps",  # epsilon
    "\u2014": "-",  # em dash
    "\u00d7": "x",  # multiplication sign
    "\u03c4": "tau",
    "\u03b1": "alpha",
}


def _plain_text(err: UnicodeError) -> tuple[bytes, int]:
    """Encoding error handler: the raw bytes of undecodable file names (surrogates),
    plain stand-ins for the report's symbols, backslash escapes for the rest."""
    assert isinstance(err, UnicodeEncodeError)
    out = []
    for char in err.object[err.start : err.end]:
        code = ord(char)
        if 0xDC80 <= code <= 0xDCFF:  # a byte of a non-UTF-8 name (surrogateescape)
            out.append(bytes([code - 0xDC00]))
        elif char in _PLAIN:
            out.append(_PLAIN[char].encode("ascii"))
        else:
            out.append(char.encode("ascii", "backslashreplace"))
    return b"".join(out), err.end


codecs.register_error("evalloc-plain", _plain_text)


def _safe_stdio() -> None:
    """Never fail to print: an ASCII-only terminal or a non-UTF-8 file name in a path
    gets plain stand-ins instead of a UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            try:
                reconfigure(errors="evalloc-plain")
            except (ValueError, OSError):  # closed or not reconfigurable
                pass


def _one_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[0] if lines else ""


def _os_error_text(err: OSError) -> str:
    """An OSError in one line: what failed and on which file."""
    what = err.strerror or _one_line(str(err)) or type(err).__name__
    names = [n for n in (err.filename, err.filename2) if n is not None]
    return f"{what}: {' -> '.join(map(str, names))}" if names else what


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``evalloc`` console script.

    Returns:
        The exit status: 0 on success; 2 for invalid arguments and for conditions of
        the machine (a file system error, too little memory, a missing optional extra,
        an unreachable Ray cluster), each said in one line; 1 when a run failed; 130
        when interrupted (Ctrl-C) and 143 when terminated (SIGTERM).
    """
    _safe_stdio()
    parser = build_parser()
    args = parser.parse_args(argv)  # argparse's own errors exit 2 with the usage
    from evalloc.core.extras import MissingExtraError
    from evalloc.experiments.backends import RunFailedError, interrupt_behind
    from evalloc.runtime.workers import EpisodeWorkerLost

    prefix = f"evalloc {args.command}: error:"
    try:
        with _sigterm_as_interrupt():
            return COMMANDS[args.command](args)
    except RunFailedError as err:
        cause = err.__cause__
        if isinstance(cause, (MemoryError, OSError, MissingExtraError)):  # the machine's
            detail = _os_error_text(cause) if isinstance(cause, OSError) else str(cause)
            print(f"{prefix} {_one_line(str(err))} ({detail or 'out of memory'})", file=sys.stderr)
            return EXIT_USAGE
        print(f"evalloc: error: {err}", file=sys.stderr)
        if cause is not None and not isinstance(cause, EpisodeWorkerLost):  # not a bug
            traceback.print_exception(cause, file=sys.stderr)
        return EXIT_FAILED
    except (ValueError, MissingExtraError) as err:  # validation, refusals, missing extras
        print(f"{prefix} {err}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError:
        print(f"{prefix} out of memory; {_memory_hint(args)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:  # the file system or the network: no space, read-only, busy
        print(f"{prefix} {_os_error_text(err)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as err:
        return _stopped(err)
    except SystemError as err:  # a signal raised while numba's code called into Python
        interrupt = interrupt_behind(err)
        if interrupt is None:
            raise
        return _stopped(interrupt)
    finally:
        _STOPPED_BY.clear()


def _memory_hint(args: argparse.Namespace) -> str:
    """Which flags to lower after a MemoryError: the grid's number of runs when that is
    what was large, else the sizes of each run."""
    sizes = "--population, --episodes-per-generation, --champion-episodes"
    if args.command == "run":
        return f"lower {sizes}"
    runs = getattr(args, "seeds", None) or getattr(args, "runs", None)
    count = "--runs" if args.command == "reproduce" else "--seeds"
    if runs is not None and runs > 10_000:
        return f"{count} {runs:,} asks for {runs:,} runs per method; lower {count}"
    return f"lower {sizes}, {count} or --workers"


def _stopped(err: KeyboardInterrupt) -> int:
    """Say how the command was stopped (Ctrl-C or SIGTERM); the exit status for it."""
    terminated = isinstance(err, Terminated) or bool(_STOPPED_BY)
    stopped = "terminated (SIGTERM)" if terminated else "interrupted"
    print(
        f"evalloc: {stopped}; finished runs are saved, run the same command again to resume",
        file=sys.stderr,
    )
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
