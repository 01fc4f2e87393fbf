"""A report counts every run once: a run's identity is its configuration.

Copies of run folders below a results folder (backups, renamed copies, a grid written
inside another, at any depth) are left out and named; evalloc writes no grid, report or
run inside a run folder.
"""

import csv
import shutil
from pathlib import Path

import pytest
from reliability_helpers import GRID, RUN, assert_one_line_error, cli, snapshot

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def grid_results(tmp_path_factory):
    """A finished grid (two allocators x two seeds) to copy."""
    from evalloc.cli import main

    d = tmp_path_factory.mktemp("grid") / "D"
    assert main([*map(str, GRID), "--out", str(d)]) == 0
    return d


def runs_of(results: Path) -> list[Path]:
    return sorted(p for p in results.iterdir() if p.is_dir() and not p.name.startswith("."))


def backup_folder(results: Path) -> int:
    runs = runs_of(results)[:2]
    (results / "backup").mkdir()
    for run in runs:
        shutil.copytree(run, results / "backup" / run.name)
    return 2


def renamed_copy(results: Path) -> int:
    run = runs_of(results)[0]
    shutil.copytree(run, results / f"{run.name}-copy")
    return 1


def deep_copy(results: Path) -> int:
    run = runs_of(results)[1]
    shutil.copytree(run, results / "a" / "b" / "c" / "old")
    return 1


def whole_grid_copied_inside(results: Path) -> int:
    shutil.copytree(results, results.parent / "tmp-copy")
    shutil.move(results.parent / "tmp-copy", results / "2026-12-19")
    return 4


def grid_inside_a_run_folder(results: Path) -> int:
    # What an older evalloc let a grid do: the same grid written inside a run folder.
    run = runs_of(results)[0]
    for copy in runs_of(results):
        shutil.copytree(copy, run / "nested" / copy.name)
    return 4


COPIES = [
    backup_folder,
    renamed_copy,
    deep_copy,
    whole_grid_copied_inside,
    grid_inside_a_run_folder,
]


@pytest.mark.parametrize("make", COPIES, ids=lambda f: f.__name__)
def test_copies_of_runs_are_counted_once_and_named(tmp_path, capsys, grid_results, make):
    results = tmp_path / "D"
    shutil.copytree(grid_results, results)
    copies = make(results)
    out = tmp_path / "report"
    status, _, err = cli(["report", results, "--out", out], capsys)
    assert status == 0, err
    with open(out / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4  # two allocators x two seeds, whatever the copies
    assert len({(r["method"], r["seed"]) for r in rows}) == 4
    assert err.count("a copy of the run in") == copies
    text = (out / "report.md").read_text()
    assert "Copies left out" in text and text.count(": the run of `") == copies
    # The counted folder of each run is the grid's own, never a copy.
    assert {r["folder"] for r in rows} == {p.name for p in runs_of(grid_results)}


def test_without_copies_nothing_is_said(tmp_path, capsys, grid_results):
    out = tmp_path / "report"
    status, _, err = cli(["report", grid_results, "--out", out], capsys)
    assert status == 0 and "copy" not in err
    assert "Copies left out" not in (out / "report.md").read_text()


@pytest.mark.parametrize("below", ["", "sub", "sub/deeper"])
@pytest.mark.parametrize("command", ["grid", "grid --report", "report --out", "run"])
def test_nothing_is_written_inside_a_run_folder(tmp_path, capsys, grid_results, below, command):
    results = tmp_path / "D"
    shutil.copytree(grid_results, results)
    run = runs_of(results)[0]
    target = run / below if below else run
    if command == "run" and not below:
        pytest.skip("a run into its own folder is the normal case")
    args = {
        "grid": [*GRID, "--out", target],
        "grid --report": [*GRID, "--report", "--out", target],
        "report --out": ["report", results, "--out", target],
        "run": [*RUN, "--out", target],
    }[command]
    before = snapshot(tmp_path)
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, "run folder")
    assert snapshot(tmp_path) == before


def test_a_report_of_a_single_run_folder_is_not_written_inside_it(tmp_path, capsys, grid_results):
    run = tmp_path / "one"
    shutil.copytree(runs_of(grid_results)[0], run)
    before = snapshot(tmp_path)
    status, _, err = cli(["report", run], capsys)
    assert_one_line_error(status, err, "--out")
    assert snapshot(tmp_path) == before
    status, _, err = cli(["report", run, "--out", tmp_path / "one-report"], capsys)
    assert status == 0, err
    assert snapshot(run) == before_run(before)
    # ... so `run --force` into it still works.
    assert cli([*RUN, "--out", run, "--force"], capsys)[0] == 0


def before_run(tree: dict) -> dict:
    return {k[len("one/") :]: v for k, v in tree.items() if k.startswith("one/")}


def test_mixed_size_methods_keep_their_size_and_no_paper_number(tmp_path, capsys):
    from evalloc.experiments.aggregate import collect
    from evalloc.experiments.report.tables import method_table
    from evalloc.experiments.storage import find_runs

    results = tmp_path / "D"
    uniform = ["grid", "--domain", "mountain-car", "--allocator", "uniform", "--seeds", "2"]
    ie = ["grid", "--domain", "mountain-car", "--allocator", "ie", "--seeds", "2"]
    common = ["--generations", "2", "--champion-episodes", "5", "--backend", "serial"]
    common += ["--no-progress", "--out", results]
    pops = {"uniform": "6", "ie": "8"}
    assert (
        cli([*uniform, "--population", "6", "--episodes-per-generation", "30", *common], capsys)[0]
        == 0
    )
    assert (
        cli([*ie, "--population", "8", "--episodes-per-generation", "40", *common], capsys)[0] == 0
    )
    methods = collect(find_runs(results)[0], curves=False)["mountain-car"]
    for m in methods:
        assert f"pop {pops[m.allocator]}" in m.label, m.label
    table = method_table(methods, "mountain-car")
    assert "≈" not in table, table  # no paper number beside methods of mixed sizes


@pytest.mark.parametrize("make", COPIES, ids=lambda f: f.__name__)
def test_load_results_counts_each_run_once_too(tmp_path, grid_results, make):
    from evalloc.experiments import load_results

    results = tmp_path / "D"
    shutil.copytree(grid_results, results)
    copies = make(results)
    with pytest.warns(UserWarning, match=f"{copies} run folder"):
        rows = load_results(results, frame=False)
    assert len(rows) == 4
