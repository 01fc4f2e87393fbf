"""Writing the report: figures, ``report.md``, ``runs.csv``.

From a results folder, :func:`write_report` draws the paper's Figures 4 and 5 per domain
(:mod:`evalloc.experiments.plots`) for the paper's allocators, and the same figures for
the allocators beyond the paper on figures of their own (so the paper's stay readable),
each set also as paired differences (each method's cumulative reward minus interval
estimation's on the same seeds, one panel per method: the curves of Figure 5 lie on
one line at its scale); every figure comes with the sentence saying what it shows;
tabulates each method's on-line mean reward per episode and final champion score with
95% confidence intervals beside the paper's numbers (:mod:`.tables`); runs pairwise
Student's t-tests on both; and judges the paper's claims (:mod:`.claims`).

The on-line mean reward per episode is the end point of Figure 5 divided by the run's
episodes, so its t-tests are the tests of both figures' claims.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evalloc.experiments.aggregate import MethodRuns, collect
from evalloc.experiments.config import RunConfig
from evalloc.experiments.plots import (
    DOMAIN_TITLES,
    display_name,
    paired_difference_caption,
    plot_curves,
    plot_paired_differences,
)
from evalloc.experiments.report.claims import Claim, check_claims, paper_methods
from evalloc.experiments.report.tables import method_table, ttest_table
from evalloc.experiments.results import run_row
from evalloc.experiments.statistics import pairwise_ttests
from evalloc.experiments.storage import (
    RUNS_CSV_COLUMNS,
    check_report_folder,
    default_report_folder,
    distinct_runs,
    find_runs,
    prepare_report_folder,
)


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote and found.

    Attributes:
        path: the Markdown file.
        figures: the PNG files.
        methods: ``{domain: [method, ...]}``.
        claims: the paper's claims, checked.
        rejected: run folders that failed verification (left out), with the reason.
        copies: run folders left out as copies of a run counted once (a run's identity
            is its configuration), each with the folder counted instead.
    """

    path: Path
    figures: list[Path]
    methods: dict[str, list[MethodRuns]]
    claims: list[Claim]
    rejected: list[tuple[Path, str]]
    copies: list[tuple[Path, Path]]


def write_report(
    results: Path | str, out: Path | str | None = None, title: str | None = None
) -> Report:
    """Figures, tables and the paper's claims from a results folder.

    Args:
        results: a results folder (every verified run folder below it is used, each
            configuration once) or a single run folder.
        out: where to write ``report.md``, ``figures/``, ``runs.csv`` and the t-test
            CSVs; ``results/report`` by default (a single run folder needs ``out``:
            no report is written inside a run folder).
        title: the report's title.

    Returns:
        What was written and found.

    Raises:
        ValueError: when ``results`` is not a folder or holds no verified run, or
            ``out`` cannot hold a report (checked before anything is written).
    """
    results = Path(results)
    if not results.is_dir():
        raise ValueError(f"results folder {results} does not exist or is not a folder")
    out = Path(out) if out is not None else default_report_folder(results)
    check_report_folder(out)  # refuses a folder evalloc did not write, touching nothing
    found, rejected = find_runs(results)
    found = [r for r in found if out not in r.folder.parents]
    runs, copies = distinct_runs(found, results)
    if not runs:
        raise ValueError(
            f"no finished runs in {results} (run `evalloc grid` or `evalloc reproduce`)"
        )
    prepare_report_folder(out)
    methods = collect(runs)
    figures: list[Path] = []
    for domain, ms in methods.items():
        for suffix, shown in _figure_sets(ms, domain):
            for which, stem in (
                ("moving", "fig4-moving-average"),
                ("cumulative", "fig5-cumulative-reward"),
            ):
                path = out / "figures" / f"{stem}-{domain}{suffix}.png"
                figure_title = None
                if suffix:
                    name = DOMAIN_TITLES.get(domain, domain)
                    figure = "Figure 4" if which == "moving" else "Figure 5"
                    figure_title = f"{name}: beyond the paper ({figure}'s axes)"
                figures.append(plot_curves(shown, which, path, figure_title))
            reference = _reference(shown)
            if reference is not None:
                path = out / "figures" / f"paired-difference-{domain}{suffix}.png"
                figures.append(plot_paired_differences(shown, reference, path))
    claims = check_claims(methods)
    rows = {run.config: run_row(run, results) for run in runs}
    _write_runs_csv(methods, rows, out / "runs.csv")
    text = _markdown(results, out, methods, claims, rejected, copies, title)
    (out / "report.md").write_text(text, encoding="utf-8", errors="backslashreplace")
    return Report(out / "report.md", figures, methods, claims, rejected, copies)


def _figure_sets(ms: list[MethodRuns], domain: str) -> list[tuple[str, list[MethodRuns]]]:
    """The figures of a domain: ``("", methods)`` for the paper's figures and, when there
    are allocators beyond the paper's four (or the paper's with other settings), a
    ``("-beyond-the-paper", ...)`` figure of them beside the paper's uniform and interval
    estimation as references, so that each figure stays readable."""
    papers = {id(m) for m in paper_methods(ms, domain)}
    if not papers or len(papers) == len(ms):
        return [("", ms)]
    ours = [m for m in ms if id(m) in papers]
    beyond = [m for m in ms if id(m) not in papers]
    references = [m for m in ours if m.allocator in ("uniform", "ie")]
    return [("", ours), ("-beyond-the-paper", references + beyond)]


def _reference(ms: list[MethodRuns]) -> MethodRuns | None:
    """The method a figure set's paired differences subtract: interval estimation with
    the paper's settings (the paper's best and the reference of the figures beyond it),
    else the set's first method; None when the set has a single method."""
    if len(ms) < 2:
        return None
    for m in ms:
        if m.allocator == "ie" and m.label == "ie":
            return m
    return ms[0]


CAPTIONS = {
    "fig4-moving-average": (
        "{name}{beyond}: reward per episode, averaged over the last {window:,} episodes, "
        "of each method (mean and 95% confidence band over runs), as the paper's Figure 4."
    ),
    "fig5-cumulative-reward": (
        "{name}{beyond}: cumulative reward of each method (mean and 95% confidence band "
        "over runs), as the paper's Figure 5; the paired differences below tell methods "
        "apart where these curves overlap."
    ),
}


def _figure_lines(ms: list[MethodRuns], domain: str) -> list[str]:
    """Every figure of a domain in the report, each with the sentence saying what it shows."""
    name = DOMAIN_TITLES.get(domain, domain)
    lines: list[str] = []
    for suffix, shown in _figure_sets(ms, domain):
        beyond = ", beyond the paper" if suffix else ""
        for stem, caption in CAPTIONS.items():
            text = caption.format(name=name, beyond=beyond, window=shown[0].window)
            lines += [f"![{name}{beyond}](figures/{stem}-{domain}{suffix}.png)", "", text, ""]
        reference = _reference(shown)
        if reference is not None:
            lines += [
                f"![{name}{beyond}: paired differences against {display_name(reference)}]"
                f"(figures/paired-difference-{domain}{suffix}.png)",
                "",
                paired_difference_caption(shown, reference),
                "",
            ]
    return lines


def _write_runs_csv(
    methods: dict[str, list[MethodRuns]], rows: dict[RunConfig, dict[str, Any]], path: Path
) -> None:
    """One row per run, in the report's order of methods: what it was (every setting),
    what it measured, which code; each taken from the run's row of
    :func:`~evalloc.experiments.results.load_results` (``rows``, by configuration)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8", errors="backslashreplace") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(RUNS_CSV_COLUMNS)
        for ms in methods.values():
            for m in ms:
                for config in m.configs:
                    writer.writerow(_runs_csv_row(rows[config], m.label, config))


def _runs_csv_row(row: dict[str, Any], label: str, config: RunConfig) -> list[Any]:
    """The columns of ``runs.csv`` (:data:`RUNS_CSV_COLUMNS`) from a runs-table row."""
    champion = row["champion_mean_return"]
    return [
        row["domain"],
        label,
        row["searcher"],
        _json(row["searcher_params"]),
        row["allocator"],
        _json(row["allocator_params"]),
        row["prior"] or "",
        row["episode_workers"],
        row["seed"],
        row["population"],
        # Made: the summary's (which the row takes over the configuration's); a run
        # written before budgets existed made all its configuration allowed.
        config.max_generations if row["generations"] is None else row["generations"],
        row["episodes_per_generation"],
        row["champion_episodes"],
        repr(float(row["online_mean_return"])),
        repr(float("nan") if champion is None else float(champion)),
        f"{row.get('wall_seconds', float('nan')):.3f}",
        str(row.get("code_commit", "unknown")),
        config.folder_name,
    ]


def _json(params: dict[str, Any]) -> str:
    return json.dumps(params, sort_keys=True, separators=(",", ":"))


def _shown(results: Path) -> str:
    """The results folder as the report names it: relative to the working directory
    when inside it, else its name alone (a report is shared; this machine's absolute
    paths mean nothing elsewhere)."""
    resolved = results.resolve()
    try:
        return resolved.relative_to(Path.cwd().resolve()).as_posix() or "."
    except ValueError:
        return resolved.name


def _markdown(
    results: Path,
    out: Path,
    methods: dict[str, list[MethodRuns]],
    claims: list[Claim],
    rejected: list[tuple[Path, str]],
    copies: list[tuple[Path, Path]],
    title: str | None,
) -> str:
    n_runs = sum(m.n_runs for ms in methods.values() for m in ms)
    episodes = sum(m.n_runs * m.configs[0].episodes for ms in methods.values() for m in ms)
    run_seconds = sum(float(np.nansum(m.wall_seconds)) for ms in methods.values() for m in ms)
    protocols = sorted({m.protocol for ms in methods.values() for m in ms})
    lines = [
        f"# {title or 'evalloc report: on-line evaluation allocation (Whiteson and Stone 2006)'}",
        "",
        f"Results: `{_shown(results)}`, {n_runs} verified runs, {episodes:,} on-line episodes, "
        f"{run_seconds / 3600:.2f} hours of run wall time (summed over runs). "
        f"Protocol: {'; '.join(protocols)}; final champions scored over "
        f"{methods[next(iter(methods))][0].configs[0].champion_episodes:,} further episodes. "
        "The paper's protocol: population 100, 100 generations x 10,000 episodes, 25 runs "
        "per method, champions over 1,000 episodes.",
        "",
        "On-line reward per episode is each run's mean return over all its episodes (the "
        "end point of Figure 5 divided by the number of episodes); intervals are 95% "
        "Student-t confidence intervals over runs; tests are two-sided Student's t-tests "
        "with equal variances (`scipy.stats.ttest_ind`), significant when p < 0.05. The "
        "paper reports the champions' scores as numbers and the on-line rewards only as "
        "plots. The moving average covers full windows only: its first point is at the "
        "end of the first window.",
        "",
        f'These runs as data: `evalloc.experiments.load_results("{_shown(results)}")` gives '
        "one row per run (every setting, the summary, the code commit; a pandas DataFrame "
        'when pandas is installed), `table="generations"` one row per generation and '
        "`episodes=True` every episode's return.",
        "",
    ]
    for domain, ms in methods.items():
        name = DOMAIN_TITLES.get(domain, domain)
        lines += [
            f"## {name}",
            "",
            *_figure_lines(ms, domain),
            method_table(ms, domain),
            "",
            f"Pairwise t-tests, on-line reward per episode ({name}):",
            "",
            ttest_table(pairwise_ttests({m.label: m.online for m in ms})),
            "",
            f"Pairwise t-tests, final champion scores ({name}):",
            "",
            ttest_table(
                pairwise_ttests({m.label: m.champion[np.isfinite(m.champion)] for m in ms})
            ),
            "",
        ]
    lines += ["## The paper's claims", ""]
    tested = [c for c in claims if c.status != "not tested"]
    untested = [c for c in claims if c.status == "not tested"]
    if tested:
        lines += ["| domain | searcher | claim | result | evidence |", "|---|---|---|---|---|"]
        for c in tested:
            result = f"**{c.status}**"
            lines.append(f"| {c.domain} | {c.searcher} | {c.text} | {result} | {c.evidence} |")
        failed = [c for c in tested if c.status == "did not hold"]
        lines += [""]
        if failed:
            lines.append(
                f"{len(failed)} of {len(tested)} checked claims did not hold on these "
                "measurements: "
                + "; ".join(f"{c.domain} ({c.searcher}): {c.text}" for c in failed)
                + "."
            )
        else:
            lines.append(f"All {len(tested)} checked claims held on these measurements.")
        lines.append("")
    else:
        lines += ["No claim could be checked on these runs (see below).", ""]
    if untested:
        lines += [
            f"{len(untested)} claims were not tested:",
            "",
            *[
                f"- {c.domain} ({c.searcher}): {c.text}: not tested ({c.evidence})"
                for c in untested
            ],
            "",
        ]
    if rejected:
        lines += [
            "## Run folders left out",
            "",
            "These folders failed verification and were not used:",
            "",
            *[f"- `{folder}`: {reason}" for folder, reason in rejected],
            "",
        ]
    if copies:
        lines += [
            "## Copies left out",
            "",
            "A run's identity is its configuration: these folders hold a run counted "
            "above from another folder (a backup, a grid written inside another), so "
            "they were not counted again:",
            "",
            *[f"- `{copy}`: the run of `{kept}`" for copy, kept in copies],
            "",
        ]
    return "\n".join(lines)
