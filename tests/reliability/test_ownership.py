"""A file evalloc did not write is never replaced, and no link is followed to write.

evalloc proves a file its own by its bytes: the sha256 that the run's manifest (or the
writing marker of a write killed part-way) lists for that name. A file that matches
neither is refused, exit 2, and nothing moves; a write killed at any point is redone.
"""

import json
import os
import shutil
import signal
from pathlib import Path

import pytest
from reliability_helpers import (
    GRID,
    RUN,
    assert_one_line_error,
    cli,
    run_cli_process,
    snapshot,
    without_timing,
)

from evalloc.experiments.storage import (
    NotOwnedError,
    check_run_folder,
    locked_results,
    locked_run,
)

DATA_FILES = [
    "returns.npy",
    "choices.npy",
    "champion_returns.npy",
    "config.json",
    "generations.csv",
    "champion.json",
]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run folder (RUN, seed 0) and one of seed 3, to copy from."""
    from evalloc.cli import main

    base = tmp_path_factory.mktemp("finished")
    assert main([*RUN, "--out", str(base / "s0")]) == 0
    assert main([*RUN, "--out", str(base / "s3"), "--seed", "3"]) == 0
    return base


def copy_run(finished: Path, name: str, to: Path) -> Path:
    shutil.copytree(finished / name, to, symlinks=True)
    return to


# ------------------------------------------------------------------ altered run files


def user_bytes(data: bytes) -> bytes:
    return b"MY OWN DATA"


def truncated(data: bytes) -> bytes:
    return data[: len(data) // 2]


def appended(data: bytes) -> bytes:
    return data + b"\n"


def one_byte_flipped(data: bytes) -> bytes:
    return data[:-1] + bytes([data[-1] ^ 1])


ALTERATIONS = [user_bytes, truncated, appended, one_byte_flipped]


@pytest.mark.parametrize("alter", ALTERATIONS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("name", [*DATA_FILES, "summary.json"])
def test_a_run_file_evalloc_did_not_write_is_refused_and_nothing_moves(
    tmp_path, capsys, finished, name, alter
):
    out = copy_run(finished, "s0", tmp_path / "R")
    (out / name).write_bytes(alter((out / name).read_bytes()))
    before = snapshot(tmp_path)
    if (name, alter) == ("summary.json", appended):
        # The same JSON, one more newline: the run still verifies and is kept untouched.
        status, _, err = cli([*RUN, "--out", out], capsys)
        assert status == 0 and "already holds this finished run" in err
        assert snapshot(tmp_path) == before
        return
    for extra in ([], ["--force", "--seed", "3"]):
        status, _, err = cli([*RUN, "--out", out, *extra], capsys)
        assert_one_line_error(status, err, name)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("name", ["returns.npy", "summary.json", "generations.csv"])
def test_the_same_holds_for_a_run_folder_of_a_grid(tmp_path, capsys, name):
    results = tmp_path / "D"
    assert cli([*GRID, "--out", results], capsys)[0] == 0
    run = sorted(p for p in results.iterdir() if p.is_dir())[1]
    (run / name).write_bytes(b"MY OWN DATA")
    before = snapshot(tmp_path)
    status, _, err = cli([*GRID, "--out", results], capsys)
    assert_one_line_error(status, err, name)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("missing", [*DATA_FILES, "summary.json", ".evalloc-run"])
def test_a_run_file_gone_is_redone_with_the_same_bytes(tmp_path, capsys, finished, missing):
    out = copy_run(finished, "s0", tmp_path / "R")
    (out / missing).unlink()
    status, _, err = cli([*RUN, "--out", out], capsys)
    assert status == 0, err
    assert without_timing(snapshot(out)) == without_timing(snapshot(finished / "s0"))


def test_a_summary_whose_numbers_were_changed_is_refused(tmp_path, capsys, finished):
    out = copy_run(finished, "s0", tmp_path / "R")
    summary = json.loads((out / "summary.json").read_text())
    summary["online_mean_return"] = 0.0
    (out / "summary.json").write_text(json.dumps(summary))
    before = snapshot(tmp_path)
    status, _, err = cli([*RUN, "--out", out], capsys)
    assert_one_line_error(status, err, "summary.json")
    assert snapshot(tmp_path) == before


def test_a_manifest_with_a_size_as_text_says_so(tmp_path, capsys, finished):
    out = copy_run(finished, "s0", tmp_path / "R")
    summary = json.loads((out / "summary.json").read_text())
    size = summary["files"]["returns.npy"]["bytes"]
    summary["files"]["returns.npy"]["bytes"] = str(size)
    (out / "summary.json").write_text(json.dumps(summary))
    from evalloc.experiments.storage import CorruptRunError, verify_run

    with pytest.raises(CorruptRunError) as info:
        verify_run(out)
    assert "bad manifest entry" in str(info.value)
    assert f"{size} bytes, the manifest says {size}" not in str(info.value)


# ------------------------------------------------------------ copied genuine markers


def marker_only(folder: Path, finished: Path) -> str:
    shutil.copy(finished / "s0" / ".evalloc-run", folder)
    (folder / "returns.npy").write_bytes(b"mine")
    return "returns.npy"


def marker_and_summary(folder: Path, finished: Path) -> str:
    for name in (".evalloc-run", "summary.json"):
        shutil.copy(finished / "s0" / name, folder)
    (folder / "config.json").write_text('{"mine": true}')
    return "config.json"


def marker_summary_and_config_of_a_run(folder: Path, finished: Path) -> str:
    for name in (".evalloc-run", "summary.json", "config.json"):
        shutil.copy(finished / "s3" / name, folder)
    (folder / "generations.csv").write_text("my,own\n1,2\n")
    return "generations.csv"


def a_writing_marker_from_another_folder(folder: Path, finished: Path) -> str:
    writing = {
        "format": "evalloc-run/1",
        "evalloc_version": "0.1.0",
        "writing": {"returns.npy": ["0" * 64]},
    }
    (folder / ".evalloc-run").write_text(json.dumps(writing))
    (folder / "returns.npy").write_bytes(b"mine")
    return "returns.npy"


COPIED_MARKERS = [
    marker_only,
    marker_and_summary,
    marker_summary_and_config_of_a_run,
    a_writing_marker_from_another_folder,
]


@pytest.mark.parametrize("make", COPIED_MARKERS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("depth", [0, 2])
def test_a_genuine_marker_copied_into_a_users_folder_vouches_for_nothing(
    tmp_path, capsys, finished, make, depth
):
    folder = tmp_path.joinpath("mine", *["sub"] * depth)
    folder.mkdir(parents=True)
    offender = make(folder, finished)
    before = snapshot(tmp_path)
    for extra in ([], ["--force"]):
        status, _, err = cli([*RUN, "--out", folder, *extra], capsys)
        assert_one_line_error(status, err, offender)
    assert snapshot(tmp_path) == before


# --------------------------------------------------------- writes killed at any point

# Kill the writer (SIGKILL: no clean-up at all) just before its k-th rename or folder
# removal in the run folder: every step of the commit.
KILL_AT = """
import os, signal
_real_replace, _real_rmdir, _steps = os.replace, os.rmdir, [0]
def _step(path):
    if os.path.abspath(os.fsdecode(path)).startswith({out!r}):
        if _steps[0] == {k}:
            os.kill(os.getpid(), signal.SIGKILL)
        _steps[0] += 1
def _replace(a, b, *args, **kwargs):
    _step(b)
    return _real_replace(a, b, *args, **kwargs)
def _rmdir(path, *args, **kwargs):
    _step(path)
    return _real_rmdir(path, *args, **kwargs)
os.replace, os.rmdir = _replace, _rmdir
"""
STEPS = 10  # the writing marker, six data files, the final marker, the summary, rmdir
SCENARIOS = [None, "s3"]  # a first write; --force over a finished run of another seed


class Killed(BaseException):
    """Stands for SIGKILL in this process: nothing catches it."""


def kill_in_process(monkeypatch, out: Path, k: int) -> None:
    """Make the k-th rename or folder removal in ``out`` stop the writer dead, with no
    clean-up (its temporary folder stays, as after SIGKILL)."""
    steps = [0]
    real_replace, real_rmdir = os.replace, os.rmdir

    def step(path):
        if os.path.abspath(os.fsdecode(path)).startswith(str(out)):
            if steps[0] == k:
                raise Killed()
            steps[0] += 1

    def replace(a, b, *args, **kwargs):
        step(b)
        return real_replace(a, b, *args, **kwargs)

    def rmdir(path, *args, **kwargs):
        step(path)
        return real_rmdir(path, *args, **kwargs)

    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(os, "rmdir", rmdir)
    monkeypatch.setattr(shutil, "rmtree", lambda *a, **kw: None)


def as_if_its_writer_died(out: Path) -> None:
    """A temporary folder of this (live) process, renamed and restamped as a dead
    writer's: what SIGKILL leaves."""
    for staging in out.glob(f".tmp-{os.getpid()}-*"):
        dead = out / staging.name.replace(f"-{os.getpid()}-", f"-{DEAD}-")
        staging.rename(dead)
        if (dead / ".evalloc-staging").exists():
            stamp = {"format": "evalloc-staging/1", "folder": dead.name, "pid": DEAD}
            (dead / ".evalloc-staging").write_text(json.dumps(stamp))


@pytest.mark.parametrize("k", range(STEPS))
@pytest.mark.parametrize("over", SCENARIOS, ids=["first-write", "force-over-another-run"])
def test_a_write_stopped_at_any_step_is_provably_evalloc_s_and_redone(
    tmp_path, capsys, monkeypatch, finished, k, over
):
    out = tmp_path / "R"
    if over is not None:
        copy_run(finished, over, out)
    args = [*RUN, "--out", out, "--force"]
    kill_in_process(monkeypatch, out, k)
    with pytest.raises(Killed):
        cli(args, capsys)
    monkeypatch.undo()
    as_if_its_writer_died(out)
    status, _, err = cli(args, capsys)
    assert status == 0, err
    assert without_timing(snapshot(out)) == without_timing(snapshot(finished / "s0"))


@pytest.mark.slow
@pytest.mark.parametrize("k, over", [(0, None), (4, "s3"), (8, None)])
def test_a_write_sigkilled_mid_commit_is_redone(tmp_path, capsys, finished, k, over):
    out = tmp_path / "R"
    if over is not None:
        copy_run(finished, over, out)
    args = [*RUN, "--out", out, "--force"]
    killed = run_cli_process(args, prelude=KILL_AT.format(out=str(out), k=k))
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()[-2000:]
    assert list(out.glob(".tmp-*"))  # its temporary folder is left, as SIGKILL leaves it
    status, _, err = cli(args, capsys)
    assert status == 0, err
    assert without_timing(snapshot(out)) == without_timing(snapshot(finished / "s0"))


def test_a_writing_marker_vouches_for_old_and_new_bytes_only(tmp_path, finished):
    out = copy_run(finished, "s0", tmp_path / "R")
    old = (out / "returns.npy").read_bytes()
    import hashlib

    writing = {
        "format": "evalloc-run/1",
        "evalloc_version": "0.1.0",
        "writing": {"returns.npy": [hashlib.sha256(old).hexdigest()]},
    }
    (out / ".evalloc-run").write_text(json.dumps(writing))
    for path in out.iterdir():
        if path.name not in (".evalloc-run", "returns.npy"):
            path.unlink()
    check_run_folder(out)  # returns.npy is vouched for
    (out / "returns.npy").write_bytes(old + b"!")
    with pytest.raises(NotOwnedError, match=r"returns\.npy"):
        check_run_folder(out)


# --------------------------------------------------------------------------- debris

DEAD = 2**22 + 1  # beyond Linux's pid_max: never a live process


def stamped(folder: Path, name: str, pid: int, stamp_name: str | None = None) -> Path:
    staging = folder / name
    staging.mkdir()
    stamp = {"format": "evalloc-staging/1", "folder": stamp_name or name, "pid": pid}
    (staging / ".evalloc-staging").write_text(json.dumps(stamp))
    (staging / "returns.npy").write_bytes(b"partial")
    return staging


def test_a_dead_writers_stamped_staging_folder_is_removed(tmp_path, capsys, finished):
    out = copy_run(finished, "s0", tmp_path / "R")
    (out / "returns.npy").unlink()
    stamped(out, f".tmp-{DEAD}-0123abcd", DEAD)
    assert cli([*RUN, "--out", out], capsys)[0] == 0
    assert without_timing(snapshot(out)) == without_timing(snapshot(finished / "s0"))


def staging_named_for_another_folder(out: Path) -> str:
    stamped(out, f".tmp-{DEAD}-0123abcd", DEAD, stamp_name=f".tmp-{DEAD}-89abcdef")
    return ".tmp-"


def staging_without_a_stamp(out: Path) -> str:
    (out / f".tmp-{DEAD}-0123abcd").mkdir()
    (out / f".tmp-{DEAD}-0123abcd" / "returns.npy").write_bytes(b"mine")
    return ".tmp-"


def staging_with_a_user_file(out: Path) -> str:
    staging = stamped(out, f".tmp-{DEAD}-0123abcd", DEAD)
    (staging / "draft.md").write_text("mine")
    return ".tmp-"


def user_tmp_cache(out: Path) -> str:
    (out / ".tmp-cache-0123abcd").mkdir()
    (out / ".tmp-cache-0123abcd" / "x").write_text("mine")
    return ".tmp-cache-0123abcd"


@pytest.mark.parametrize(
    "make",
    [
        staging_named_for_another_folder,
        staging_without_a_stamp,
        staging_with_a_user_file,
        user_tmp_cache,
    ],
    ids=lambda f: f.__name__,
)
def test_temporary_folders_not_provably_evalloc_s_are_refused(tmp_path, capsys, finished, make):
    out = copy_run(finished, "s0", tmp_path / "R")
    (out / "returns.npy").unlink()  # a redo is due
    offender = make(out)
    before = snapshot(tmp_path)
    status, _, err = cli([*RUN, "--out", out], capsys)
    assert_one_line_error(status, err, offender)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("pid", [DEAD, os.getppid()], ids=["dead", "alive"])
def test_an_empty_staging_folder_goes_when_its_writer_is_gone(tmp_path, capsys, finished, pid):
    out = copy_run(finished, "s0", tmp_path / "R")
    (out / f".tmp-{pid}-0123abcd").mkdir()  # a writer killed before its stamp was written
    assert cli([*RUN, "--out", out], capsys)[0] == 0
    assert (out / f".tmp-{pid}-0123abcd").is_dir() == (pid != DEAD)


USER_DEBRIS_IN_RESULTS = [
    ("dir", ".tmp-cache-0123abcd", None),
    ("dir", ".trash-old-run-89abcdef", None),
    ("dir", ".tmp-old-run-1-89abcdef", None),
    ("file", ".tmp-grid.json-1-89abcdef", b'{\n  "format": "evalloc-grid/1", "ru'),  # pid 1 lives
    ("file", f".tmp-grid.json-{DEAD}-89abcdef", b"my own notes"),
    ("file", f".tmp-notes.json-{DEAD}-89abcdef", b""),
]


@pytest.mark.parametrize("kind, name, content", USER_DEBRIS_IN_RESULTS)
def test_a_grid_deletes_nothing_in_its_folder_it_cannot_prove_is_its_debris(
    tmp_path, capsys, kind, name, content
):
    results = tmp_path / "D"
    assert cli([*GRID, "--out", results], capsys)[0] == 0
    if kind == "dir":
        (results / name).mkdir()
    else:
        (results / name).write_bytes(content)
    before = snapshot(results)
    assert cli([*GRID, "--out", results], capsys)[0] == 0
    assert snapshot(results) == before


def test_a_dead_grids_temporary_grid_file_is_removed(tmp_path, capsys):
    results = tmp_path / "D"
    assert cli([*GRID, "--out", results], capsys)[0] == 0
    debris = results / f".tmp-grid.json-{DEAD}-89abcdef"
    debris.write_bytes(b'{\n  "format": "evalloc-grid/1", "ru')
    assert cli([*GRID, "--out", results], capsys)[0] == 0
    assert not debris.exists()


# ----------------------------------------------------------------- one lock for all


@pytest.fixture
def results(tmp_path, capsys):
    d = tmp_path / "D"
    assert cli([*GRID, "--out", d], capsys)[0] == 0
    return d


def a_run_of(results: Path) -> Path:
    return sorted(p for p in results.iterdir() if p.is_dir() and not p.name.startswith("."))[0]


@pytest.mark.parametrize("where", ["a run of the grid", "a new folder in it", "nested deeper"])
def test_run_force_into_a_grid_s_folder_waits_for_no_grid(results, capsys, where):
    target = {
        "a run of the grid": a_run_of(results),
        "a new folder in it": results / "mine",
        "nested deeper": results / "a" / "b",
    }[where]
    before = snapshot(results)
    with locked_results(results):  # a grid is running
        status, _, err = cli([*RUN, "--out", target, "--force", "--seed", "7"], capsys)
    assert_one_line_error(status, err, "another evalloc process")
    assert snapshot(results) == before


def test_a_grid_waits_for_no_run_writing_one_of_its_folders(results, capsys):
    (a_run_of(results) / "returns.npy").unlink()  # the grid would redo it
    before = snapshot(results)
    with locked_run(a_run_of(results)):  # `evalloc run --out` is writing it
        status, _, err = cli([*GRID, "--out", results], capsys)
    assert_one_line_error(status, err, "another evalloc process")
    assert snapshot(results) == before


def test_two_runs_into_one_folder_exclude_each_other(tmp_path, capsys):
    with locked_run(tmp_path / "R"):
        status, _, err = cli([*RUN, "--out", tmp_path / "R"], capsys)
    assert_one_line_error(status, err, "another evalloc process")


# -------------------------------------------------------------------------- links


def link_to_folder(tmp_path: Path) -> tuple[Path, Path]:
    target = tmp_path / "target"
    target.mkdir()
    (target / "precious.txt").write_text("mine")
    (tmp_path / "link").symlink_to(target)
    return tmp_path / "link", target


def dangling_link(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    return tmp_path / "link", tmp_path / "nowhere"


@pytest.mark.parametrize("make", [link_to_folder, dangling_link], ids=lambda f: f.__name__)
@pytest.mark.parametrize("command", ["run", "grid", "grid --report", "report"])
def test_an_out_folder_that_is_a_link_is_never_followed(tmp_path, capsys, results, make, command):
    link, _ = make(tmp_path)
    args = {
        "run": [*RUN, "--out", link],
        "grid": [*GRID, "--out", link],
        "grid --report": [*GRID, "--report", "--out", link],
        "report": ["report", results, "--out", link],
    }[command]
    before = snapshot(tmp_path)
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, "symbolic link")
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("points_to", ["a new file", "an existing file", "a folder"])
def test_a_lock_file_that_is_a_link_is_refused(results, tmp_path, capsys, points_to):
    outside = tmp_path / "outside"
    if points_to == "an existing file":
        outside.write_text("mine")
    elif points_to == "a folder":
        outside.mkdir()
    (results / ".lock").unlink()
    (results / ".lock").symlink_to(outside)
    before = snapshot(tmp_path)
    for args in ([*GRID, "--out", results], [*RUN, "--out", a_run_of(results), "--force"]):
        status, _, err = cli(args, capsys)
        assert_one_line_error(status, err, ".lock")
    assert snapshot(tmp_path) == before


def test_a_report_folder_with_an_evalloc_header_but_no_marker_is_refused(results, tmp_path, capsys):
    assert cli(["report", results], capsys)[0] == 0
    for variation in ("runs.csv and report.md", "runs.csv only", "a header line only"):
        out = tmp_path / variation.replace(" ", "-")
        out.mkdir()
        if variation == "a header line only":
            header = (results / "report" / "runs.csv").read_text().splitlines()[0]
            (out / "runs.csv").write_text(header + "\n")
        else:
            shutil.copy(results / "report" / "runs.csv", out)
        if "report.md" in variation:
            (out / "report.md").write_text("# my own report")
        before = snapshot(out)
        status, _, err = cli(["report", results, "--out", out], capsys)
        assert_one_line_error(status, err, ".evalloc-report")
        assert snapshot(out) == before
