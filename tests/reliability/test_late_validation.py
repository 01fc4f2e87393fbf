"""Everything that would fail hours in fails before the first episode, in one line."""

import errno
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from reliability_helpers import GRID, RUN, TINY, assert_one_line_error, cli, snapshot

from evalloc.allocators import ALLOCATORS

WARMING_UP = sorted(name for name, cls in ALLOCATORS.items() if cls.warms_up)


def test_the_registry_knows_which_allocators_warm_up():
    assert set(WARMING_UP) >= {"softmax", "ie", "moss", "ada-ucb", "kg", "thompson", "kalman"}


@pytest.mark.parametrize("name", WARMING_UP)
def test_a_budget_below_the_population_is_refused_before_any_episode(tmp_path, capsys, name):
    out = tmp_path / "x"
    params = ["--param", "tau=50"] if name == "softmax" else []
    args = ["run", "--domain", "mountain-car", "--allocator", name, *params, "--out", out]
    args += ["--population", "20", "--episodes-per-generation", "19", "--no-progress"]
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, name, "episodes_per_generation (19)", "20 candidates")
    assert not out.exists()


def test_a_grid_validates_every_configuration_before_running_any(tmp_path, capsys):
    d = tmp_path / "D"
    # uniform is fine with 5 episodes for 6 candidates; ie (second) is not.
    args = ["grid", "--domain", "mountain-car", "scheduling", "--allocator", "uniform", "ie"]
    args += ["--seeds", "2", "--population", "6", "--generations", "1"]
    args += ["--episodes-per-generation", "5", "--out", d, "--backend", "serial", "--no-progress"]
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, "'ie'")
    assert not d.exists()
    args = [*GRID[:-4], "--allocator", "uniform", "nope", "--out", d, "--no-progress"]
    status, _, err = cli([a for a in args if a != "ie"], capsys)
    assert status == 2 and not d.exists()


@pytest.mark.parametrize(
    "sizes, flag",
    [
        (["--champion-episodes", "100000000000"], "--champion-episodes"),
        (["--population", "10000000000"], "--population"),
        (["--generations", "1000000000", "--episodes-per-generation", "1000000"], "--generations"),
    ],
)
def test_sizes_that_cannot_fit_in_memory_are_refused_up_front(tmp_path, capsys, sizes, flag):
    out = tmp_path / "x"
    args = ["run", "--domain", "scheduling", "--allocator", "uniform", *sizes, "--out", out]
    status, _, err = cli([*args, "--no-progress"], capsys)
    assert_one_line_error(status, err, "of memory", flag)
    assert not out.exists()


def test_the_kalman_allocators_covariance_counts_too(tmp_path, capsys):
    args = ["run", "--domain", "mountain-car", "--allocator", "kalman", "--population", "400000"]
    status, _, err = cli(
        [*args, "--episodes-per-generation", "400000", "--out", tmp_path / "x"], capsys
    )
    assert_one_line_error(status, err, "the population", "--population")


def test_a_grid_that_cannot_fit_on_disk_is_refused_before_it_runs(tmp_path, capsys, monkeypatch):
    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda path: real(path)._replace(free=10_000))
    status, _, err = cli([*GRID, "--out", tmp_path / "D"], capsys)
    assert_one_line_error(status, err, "disk space", "10.0 kB")
    assert not [p for p in (tmp_path / "D").glob("*/summary.json")]


def refuse_writes(errno_code):
    def refuse(*args, **kwargs):
        raise OSError(errno_code, os.strerror(errno_code))

    return refuse


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.ENOSPC, errno.EDQUOT])
def test_an_out_folder_that_cannot_be_written_is_probed_first(tmp_path, capsys, monkeypatch, code):
    import tempfile

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse_writes(code))
    for args in ([*RUN, "--out", tmp_path / "r"], [*GRID, "--out", tmp_path / "g"]):
        status, _, err = cli(args, capsys)
        assert_one_line_error(status, err, "cannot write into", os.strerror(code))
    assert list(tmp_path.iterdir()) == []


def mount_tmpfs(where: Path, *options: str) -> bool:
    where.mkdir()
    command = ["mount", "-t", "tmpfs", "-o", ",".join(["size=8m", *options]), "tmpfs", str(where)]
    try:
        return subprocess.run(command, capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


@pytest.fixture
def read_only_mount(tmp_path):
    where = tmp_path / "ro"
    if not mount_tmpfs(where, "ro"):
        pytest.skip("cannot mount a file system here (needs root)")
    yield where
    subprocess.run(["umount", str(where)], capture_output=True, timeout=30)


@pytest.fixture
def mount_point(tmp_path):
    where = tmp_path / "mnt"
    if not mount_tmpfs(where):
        pytest.skip("cannot mount a file system here (needs root)")
    yield where
    subprocess.run(["umount", str(where)], capture_output=True, timeout=30)


def test_a_read_only_file_system_is_refused_before_any_episode(read_only_mount, capsys):
    for args in ([*RUN, "--out", read_only_mount], [*RUN, "--out", read_only_mount / "new"]):
        status, _, err = cli(args, capsys)
        assert_one_line_error(status, err, "Read-only file system")
    status, _, err = cli([*GRID, "--out", read_only_mount / "g"], capsys)
    assert_one_line_error(status, err, "Read-only file system")


def test_a_mount_point_is_written_in_place(mount_point, capsys):
    assert cli([*RUN, "--out", mount_point], capsys)[0] == 0  # no rename of the mount
    (mount_point / "lost+found").mkdir()
    before = snapshot(mount_point)
    status, _, err = cli([*RUN, "--out", mount_point, "--seed", "9", "--force"], capsys)
    assert_one_line_error(status, err, "lost+found")
    assert snapshot(mount_point) == before


def test_grid_into_the_current_empty_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli([*GRID, "--out", "."], capsys)[0] == 0
    assert (tmp_path / ".evalloc-results").is_file() and (tmp_path / "grid.json").is_file()


def test_a_report_without_matplotlib_is_refused_before_the_grid(tmp_path):
    from reliability_helpers import run_cli_process, without_module

    result = run_cli_process(
        [*GRID, "--out", tmp_path / "D", "--report"],
        prelude=without_module("matplotlib"),
    )
    err = result.stderr.decode()
    assert result.returncode == 2 and 'pip install "evalloc[plots]"' in err, err
    assert not (tmp_path / "D").exists()


def test_sizes_are_checked_for_the_tiny_default_too(tmp_path, capsys):
    assert cli([*RUN, "--out", tmp_path / "ok"], capsys)[0] == 0
    assert "--population" in TINY


@pytest.mark.parametrize(
    "searcher, prior, needs",
    [
        ("cma", "lineage", "knows each candidate's parents"),
        ("es", "lineage", "knows each candidate's parents"),
        ("neat", "kernel", "candidates that are parameter vectors"),
    ],
)
def test_a_prior_the_searcher_cannot_feed_is_refused_before_any_episode(
    tmp_path, capsys, searcher, prior, needs
):
    if searcher == "es":
        pytest.importorskip("torch")
    out = tmp_path / "x"
    args = ["run", "--domain", "mountain-car", "--allocator", "thompson", "--searcher", searcher]
    args += ["--prior", prior, *TINY, "--out", out, "--no-progress"]
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, needs)
    assert not out.exists()


def test_a_correlated_lineage_prior_needs_the_searchers_distances():
    from evalloc.priors import LineagePrior

    class ParentsOnly:  # lineage, but no distance_matrix()
        def parents(self, i):
            return ()

    LineagePrior().check_compatible(ParentsOnly())
    with pytest.raises(ValueError, match=r"distance_matrix\(\)"):
        LineagePrior(correlated=True).check_compatible(ParentsOnly())
