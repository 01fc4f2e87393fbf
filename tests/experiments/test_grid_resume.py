"""A grid killed part-way resumes, redoes only unfinished runs, and ends identical."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from experiment_helpers import folder_contents, small_grid

from evalloc.experiments.backends import SerialBackend
from evalloc.experiments.progress import Progress
from evalloc.experiments.runner import run_grid
from evalloc.experiments.storage import CorruptRunError, verify_run

# Runs of a few tenths of a second: long enough to kill the grid between runs.
GRID = small_grid(seeds=(0, 1, 2, 3), generations=3, episodes_per_generation=1000)


class Executed(Progress):
    def __init__(self):
        self.keys = []
        self.notes = []

    def note(self, message):
        self.notes.append(message)

    def run_finished(self, key, wall_seconds):
        self.keys.append(key)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("uninterrupted")
    run_grid(GRID.configs(), out, SerialBackend())
    return folder_contents(out)


def finished(out: Path) -> set[str]:
    done = set()
    for config in GRID.configs():
        try:
            verify_run(out / config.folder_name, expected=config)
            done.add(config.folder_name)
        except CorruptRunError:
            pass
    return done


def children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.parametrize("backend", ["serial", "processes"])
def test_sigkilled_grid_resumes_and_ends_identical(tmp_path, uninterrupted, backend):
    spec = tmp_path / "grid.json"
    spec.write_text(json.dumps(GRID.to_dict()))
    out = tmp_path / "results"
    cmd = [sys.executable, "-m", "evalloc.cli", "grid", "--spec", str(spec), "--out", str(out)]
    cmd += ["--backend", backend, "--workers", "2", "--no-progress"]
    driver = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while time.monotonic() < deadline and driver.poll() is None:
        if backend == "processes" and Path("/proc").is_dir():
            workers = sorted(set(workers) | set(children(driver.pid)))
        if len(finished(out)) >= 2 if out.exists() else False:
            break
        time.sleep(0.02)
    assert driver.poll() is None, driver.stderr.read().decode()
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait()
    driver.stderr.close()

    before = finished(out)
    total = len(GRID.configs())
    assert 2 <= len(before) < total, "the kill must land part-way through the grid"

    if backend == "processes" and Path("/proc").is_dir():
        assert workers, "the driver had started its worker pool"
    if workers:  # the pool's workers notice the driver is gone and exit on their own
        deadline = time.monotonic() + 10
        while any(alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(alive(p) for p in workers)

    progress = Executed()
    outcome = run_grid(GRID.configs(), out, SerialBackend(), progress)
    assert set(progress.keys).isdisjoint(before)
    assert set(progress.keys) | before == {c.folder_name for c in GRID.configs()}
    assert outcome.executed == total - len(before)
    assert folder_contents(out) == uninterrupted
    assert not [p for p in out.iterdir() if p.name.startswith(".tmp-")]


def truncate(folder: Path) -> None:
    path = folder / "returns.npy"
    path.write_bytes(path.read_bytes()[:-8])


def flip_byte(folder: Path) -> None:
    path = folder / "champion_returns.npy"
    data = bytearray(path.read_bytes())
    data[len(data) // 2 + 40] ^= 0x01
    path.write_bytes(bytes(data))


def drop_summary(folder: Path) -> None:
    (folder / "summary.json").unlink()


def drop_returns(folder: Path) -> None:
    (folder / "returns.npy").unlink()


@pytest.mark.parametrize("damage", [truncate, flip_byte])
def test_a_file_whose_bytes_evalloc_did_not_write_is_refused_not_redone(tmp_path, damage):
    # A checksum that does not match proves evalloc did not write those bytes: they are
    # not replaced (tests/reliability/test_ownership.py tries every run file).
    from evalloc.experiments.storage import NotOwnedError

    grid = small_grid(seeds=(0,))
    configs = grid.configs()
    run_grid(configs, tmp_path, SerialBackend())
    damage(tmp_path / configs[2].folder_name)
    before = folder_contents(tmp_path)
    with pytest.raises(NotOwnedError, match="is not the file evalloc wrote"):
        run_grid(configs, tmp_path, SerialBackend())
    assert folder_contents(tmp_path) == before


@pytest.mark.parametrize("damage", [drop_summary, drop_returns])
def test_a_damaged_run_is_detected_and_redone(tmp_path, damage):
    grid = small_grid(seeds=(0,))
    configs = grid.configs()
    run_grid(configs, tmp_path, SerialBackend())
    reference = folder_contents(tmp_path)
    victim = configs[2]
    damage(tmp_path / victim.folder_name)

    progress = Executed()
    outcome = run_grid(configs, tmp_path, SerialBackend(), progress)
    assert progress.keys == [victim.folder_name]
    assert outcome.executed == 1 and outcome.reused == len(configs) - 1
    assert any(victim.folder_name in note for note in progress.notes)
    assert folder_contents(tmp_path) == reference
