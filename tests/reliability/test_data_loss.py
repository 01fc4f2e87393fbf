"""evalloc deletes or replaces only what it can prove it wrote; anything else in the
target makes it refuse (exit 2, one line naming the file) and touch nothing."""

import json
import os
from pathlib import Path

import pytest
from reliability_helpers import (
    GRID,
    RUN,
    assert_one_line_error,
    cli,
    snapshot,
    without_timing,
)

from evalloc.experiments.storage import (
    NotOwnedError,
    check_run_folder,
    locked_results,
    verify_run,
)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A real finished run folder (of RUN with seed 0) to copy files from."""
    out = tmp_path_factory.mktemp("finished") / "run"
    from evalloc.cli import main

    assert main([*RUN, "--out", str(out)]) == 0
    return out


def user_config(folder: Path, finished: Path) -> None:
    (folder / "config.json").write_text("{}")


def user_config_copied_from_a_run(folder: Path, finished: Path) -> None:
    (folder / "config.json").write_bytes((finished / "config.json").read_bytes())


def user_project(folder: Path, finished: Path) -> None:
    (folder / "config.json").write_text('{"name": "my project"}')
    (folder / "src").mkdir()
    (folder / "src" / "main.py").write_text("print('mine')\n")


def user_notes(folder: Path, finished: Path) -> None:
    (folder / "notes.txt").write_text("do not delete")


def user_tmp_folder(folder: Path, finished: Path) -> None:
    (folder / ".tmp-123-abcdef12").mkdir()
    (folder / ".tmp-123-abcdef12" / "draft.md").write_text("mine")


def fake_marker(folder: Path, finished: Path) -> None:
    (folder / ".evalloc-run").write_text('{"format": "someone-else/1"}')
    (folder / "returns.npy").write_bytes(b"not evalloc's")


def run_files_without_marker(folder: Path, finished: Path) -> None:
    for name in ("config.json", "returns.npy", "choices.npy", "generations.csv"):
        (folder / name).write_bytes((finished / name).read_bytes())


def a_finished_run_with_a_user_file(folder: Path, finished: Path) -> None:
    for path in finished.iterdir():
        (folder / path.name).write_bytes(path.read_bytes())
    (folder / "my-analysis.ipynb").write_text("{}")
    (folder / "summary.json").write_text("{}")  # damaged: it would be redone


USER_FOLDERS = [
    (user_config, "config.json"),
    (user_config_copied_from_a_run, "config.json"),
    (user_project, "src"),
    (user_notes, "notes.txt"),
    (user_tmp_folder, ".tmp-123-abcdef12"),
    (fake_marker, ".evalloc-run"),
    (run_files_without_marker, "choices.npy"),
    (a_finished_run_with_a_user_file, "my-analysis.ipynb"),
]


@pytest.mark.parametrize("make, offender", USER_FOLDERS, ids=[m.__name__ for m, _ in USER_FOLDERS])
def test_run_refuses_a_folder_it_did_not_write_and_touches_nothing(
    tmp_path, capsys, finished_run, make, offender
):
    folder = tmp_path / "P"
    folder.mkdir()
    make(folder, finished_run)
    before = snapshot(tmp_path)
    status, _, err = cli([*RUN, "--out", folder], capsys)
    assert_one_line_error(status, err, offender)
    status, _, err = cli([*RUN, "--out", folder, "--seed", "3", "--force"], capsys)
    assert_one_line_error(status, err, offender)
    assert snapshot(tmp_path) == before


def test_run_refuses_a_link_and_a_file(tmp_path, capsys, finished_run):
    target = tmp_path / "elsewhere"
    target.mkdir()
    (tmp_path / "link").symlink_to(target)
    (tmp_path / "file").write_text("x")
    before = snapshot(tmp_path)
    status, _, err = cli([*RUN, "--out", tmp_path / "link"], capsys)
    assert_one_line_error(status, err, "symbolic link")
    status, _, err = cli([*RUN, "--out", tmp_path / "file"], capsys)
    assert_one_line_error(status, err, "is a file")
    status, _, err = cli([*RUN, "--out", tmp_path / "file" / "below"], capsys)
    assert_one_line_error(status, err, "which is a file")
    assert snapshot(tmp_path) == before


def test_run_replaces_its_own_folder_and_keeps_nothing_else(tmp_path, capsys):
    out = tmp_path / "one"
    assert cli([*RUN, "--out", out], capsys)[0] == 0
    first = snapshot(out)
    assert ".evalloc-run" in first and "summary.json" in first
    # Damaged (the summary and a data file gone): redone in place, same bytes. (A file
    # whose bytes evalloc did not write is refused instead: tests/reliability/test_ownership.py.)
    (out / "summary.json").unlink()
    (out / "returns.npy").unlink()
    assert cli([*RUN, "--out", out], capsys)[0] == 0
    again = snapshot(out)
    assert {k for k in again if k != "summary.json"} == {k for k in first if k != "summary.json"}
    assert all(again[k] == first[k] for k in first if k != "summary.json")
    # Another configuration needs --force, and then replaces only evalloc's files.
    assert cli([*RUN, "--out", out, "--seed", "4"], capsys)[0] == 2
    assert cli([*RUN, "--out", out, "--seed", "4", "--force"], capsys)[0] == 0
    assert json.loads((out / "config.json").read_text())["seed"] == 4
    assert sorted(snapshot(out)) == sorted(first)


def test_run_into_the_current_folder_and_a_new_nested_one(tmp_path, capsys, monkeypatch):
    here = tmp_path / "empty"
    here.mkdir()
    monkeypatch.chdir(here)
    assert cli([*RUN, "--out", "."], capsys)[0] == 0
    verify_run(here)
    assert cli([*RUN, "--out", tmp_path / "a" / "b" / "c"], capsys)[0] == 0
    verify_run(tmp_path / "a" / "b" / "c")


def test_a_finished_run_with_a_user_file_is_reused_not_touched(tmp_path, capsys):
    out = tmp_path / "one"
    assert cli([*RUN, "--out", out], capsys)[0] == 0
    (out / "notes.txt").write_text("mine")
    before = snapshot(tmp_path)
    status, _, err = cli([*RUN, "--out", out], capsys)
    assert status == 0 and "already holds this finished run" in err
    assert snapshot(tmp_path) == before


def user_grid_spec(d: Path) -> None:
    (d / "grid.json").write_text(json.dumps({"domains": ["mountain-car"], "seeds": 3}))


def user_tmp_file(d: Path) -> None:
    (d / ".tmp-important").write_text("mine")


def user_trash_folder(d: Path) -> None:
    (d / ".trash-photos").mkdir()
    (d / ".trash-photos" / "cat.jpg").write_bytes(b"\xff\xd8")


def user_lock_only(d: Path) -> None:
    (d / ".lock").write_text("")
    (d / "data.csv").write_text("a,b\n")


GRID_FOLDERS = [
    (user_grid_spec, "grid.json"),
    (user_tmp_file, ".tmp-important"),
    (user_trash_folder, ".trash-photos"),
    (user_lock_only, ".lock"),
]


@pytest.mark.parametrize("make, offender", GRID_FOLDERS, ids=[m.__name__ for m, _ in GRID_FOLDERS])
def test_grid_refuses_a_folder_it_did_not_write(tmp_path, capsys, make, offender):
    d = tmp_path / "D"
    d.mkdir()
    make(d)
    before = snapshot(tmp_path)
    status, _, err = cli([*GRID, "--out", d], capsys)
    assert_one_line_error(status, err, offender)
    assert snapshot(tmp_path) == before


def test_a_spec_inside_the_out_folder_is_never_overwritten(tmp_path, capsys):
    d = tmp_path / "D"
    d.mkdir()
    spec = {
        "domains": ["mountain-car"],
        "searchers": ["neat"],
        "allocators": ["uniform"],
        "seeds": 1,
        "population": 6,
        "generations": 2,
        "episodes_per_generation": 30,
        "champion_episodes": 5,
    }
    (d / "grid.json").write_text(json.dumps(spec))
    before = snapshot(tmp_path)
    args = ["grid", "--spec", d / "grid.json", "--out", d, "--backend", "serial", "--no-progress"]
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, "grid.json")
    assert snapshot(tmp_path) == before


@pytest.fixture
def results(tmp_path, capsys):
    d = tmp_path / "D"
    assert cli([*GRID, "--out", d], capsys)[0] == 0
    return d


def run_folders(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith("."))


def test_a_grid_leaves_what_it_did_not_write_in_its_own_folder(results, capsys):
    (results / "notes.md").write_text("mine")
    (results / ".tmp-mine").write_text("mine")
    (results / ".trash-mine").mkdir()
    (results / ".trash-mine" / "keep.txt").write_text("mine")
    run = run_folders(results)[0]
    (run / "notes.txt").write_text("mine, inside a finished run")
    before = snapshot(results)
    status, _, err = cli([*GRID, "--out", results], capsys)
    assert status == 0, err
    assert snapshot(results) == {**before, "grid.json": before["grid.json"]}


def test_a_damaged_run_holding_a_user_file_is_not_redone(results, capsys):
    run = run_folders(results)[0]
    (run / "returns.npy").write_bytes(b"damaged")
    (run / "plot.png").write_bytes(b"mine")
    before = snapshot(results)
    status, _, err = cli([*GRID, "--out", results], capsys)
    assert_one_line_error(status, err, "plot.png")
    assert snapshot(results) == before


def test_a_run_folder_replaced_by_a_link_is_not_followed(results, tmp_path, capsys):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("mine")
    run = run_folders(results)[0]
    for path in run.iterdir():
        path.unlink()
    run.rmdir()
    run.symlink_to(outside)
    before = snapshot(tmp_path)
    status, _, err = cli([*GRID, "--out", results], capsys)
    assert_one_line_error(status, err, "symbolic link")
    assert snapshot(tmp_path) == before


def test_a_run_file_replaced_by_a_link_is_not_written_through(results, tmp_path, capsys):
    outside = tmp_path / "outside.npy"
    outside.write_bytes(b"mine")
    run = run_folders(results)[0]
    (run / "returns.npy").unlink()
    (run / "returns.npy").symlink_to(outside)
    before = snapshot(tmp_path)
    status, _, err = cli([*GRID, "--out", results], capsys)
    assert_one_line_error(status, err, "returns.npy")
    assert snapshot(tmp_path) == before


def test_evalloc_debris_is_cleared_and_a_killed_commit_is_redone(results, capsys):
    reference = snapshot(results)
    run = run_folders(results)[0]
    # A writer killed mid-commit: some files moved in, no summary yet, and its stamped
    # temporary folder (pid 2**22 + 1: beyond pid_max, so not alive) left behind; and
    # the temporary grid.json of a grid killed while writing it.
    dead = 2**22 + 1
    (run / "summary.json").unlink()
    (run / "choices.npy").unlink()
    staging = run / f".tmp-{dead}-0123abcd"
    staging.mkdir()
    stamp = {"format": "evalloc-staging/1", "folder": staging.name, "pid": dead}
    (staging / ".evalloc-staging").write_text(json.dumps(stamp))
    (staging / "choices.npy").write_bytes(b"partial")
    (results / f".tmp-grid.json-{dead}-89abcdef").write_text('{\n  "format": "evalloc-grid/1"')
    status, _, err = cli([*GRID, "--out", results], capsys)
    assert status == 0, err
    assert without_timing(snapshot(results)) == without_timing(reference)


def test_a_live_writers_temporary_folder_is_left_alone(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / ".evalloc-run").write_text('{"format": "evalloc-run/1"}')
    live = folder / f".tmp-{os.getppid()}-0123abcd"
    live.mkdir()
    check_run_folder(folder)  # evalloc's: may be written
    from evalloc.experiments.storage import remove_staging_debris

    remove_staging_debris(folder)
    assert live.is_dir()


def test_check_run_folder_names_the_offending_file(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / ".evalloc-run").write_text('{"format": "evalloc-run/1"}')
    (folder / "x.bin").write_bytes(b"")
    with pytest.raises(NotOwnedError, match=r"x\.bin") as info:
        check_run_folder(folder)
    assert info.value.path == folder / "x.bin"


def test_the_lock_still_refuses_a_second_grid(results):
    with locked_results(results), pytest.raises(ValueError, match="another evalloc process"):
        with locked_results(results):
            pass


def user_report(out: Path) -> None:
    (out / "report.md").write_text("# my own report")


def user_figures(out: Path) -> None:
    (out / "figures").mkdir()
    (out / "figures" / "fig.png").write_bytes(b"mine")


@pytest.mark.parametrize("make", [user_report, user_figures])
def test_report_refuses_a_folder_it_did_not_write(results, tmp_path, capsys, make):
    out = tmp_path / "R"
    out.mkdir()
    make(out)
    before = snapshot(out)
    status, _, err = cli(["report", results, "--out", out], capsys)
    assert_one_line_error(status, err, str(out))
    assert snapshot(out) == before


def test_report_rewrites_its_own_folder_only(results, tmp_path, capsys):
    assert cli(["report", results], capsys)[0] == 0
    assert cli(["report", results], capsys)[0] == 0  # marked: rewritten
    # A runs.csv with evalloc's header proves nothing: only the marker does.
    unmarked = tmp_path / "unmarked"
    unmarked.mkdir()
    (unmarked / "runs.csv").write_bytes((results / "report" / "runs.csv").read_bytes())
    (unmarked / "report.md").write_text("mine")
    status, _, err = cli(["report", results, "--out", unmarked], capsys)
    assert_one_line_error(status, err, ".evalloc-report")
    assert (unmarked / "report.md").read_text() == "mine"
