"""The ``evalloc`` command line's grammar: the argparse parser, its argument types and
its help texts.

:func:`build_parser` is the whole of it; what the parsed arguments ask for (a run's
configuration, a grid) is :mod:`evalloc.cli.configs`, and what each command does with
them is :mod:`evalloc.cli.commands`. Argument types refuse bad values here, so that
argparse reports them with the usage and status 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from evalloc import paper
from evalloc.paper import SIZES as PAPER_SIZES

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


def _seconds_value(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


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

    parser = argparse.ArgumentParser(
        prog="evalloc",
        description="On-line evaluation allocation for noisy policy search "
        "(Whiteson and Stone, GECCO 2006): run experiments, grids and the paper's report.",
        epilog="Run 'evalloc COMMAND --help' for the options of each command.",
    )
    parser.add_argument("--version", action="version", version=f"evalloc {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_run(commands)
    _add_grid(commands)
    _add_report(commands)
    _add_reproduce(commands)
    _add_warm_up(commands)
    return parser


def _add_run(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``evalloc run``: one configuration into one folder."""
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


def _add_grid(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``evalloc grid``: a grid of configurations, resumable."""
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


def _add_report(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``evalloc report``: the report of a results folder."""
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


def _add_reproduce(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``evalloc reproduce``: the paper's experiment, reduced or --full."""
    REDUCED = paper.REDUCED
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


def _add_warm_up(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``evalloc warm-up``: compile the numba kernels now."""
    commands.add_parser(
        "warm-up",
        help="compile the numba kernels now, so that no run pays for it",
        description="Run every compiled kernel (both domains' episodes, the network "
        "forward pass, every allocator's rule) once on a tiny input. numba caches what "
        "it compiles on disk: the first process after an install otherwise spends "
        "several seconds of CPU compiling; later ones load the kernels in a fraction of "
        "that. Prints the CPU seconds per part.",
    )
