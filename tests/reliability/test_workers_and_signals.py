"""A lost worker does not stop a grid, and SIGTERM stops one as cleanly as Ctrl-C.

The grid runs as ``evalloc grid`` in a child process; the tests kill its worker
processes (SIGKILL) or signal it, then check its exit status and messages, that no
process is left behind, and that the results (after resuming, where stopped) are byte
for byte those of an uninterrupted serial grid. They wait on what the code makes
observable, never on the clock: a run folder written, and the events the workers
announce (``EVALLOC_WORKER_EVENTS``: a run started, a generation done, by which pid).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from reliability_helpers import snapshot, without_timing

from evalloc.experiments.backends import EVENTS_ENV, SerialBackend
from evalloc.experiments.grid import Component, Grid
from evalloc.experiments.runner import run_grid

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")

# Runs of about a second each in a warm worker (the compiled loop): long enough to kill
# a worker in the middle of one and to stop the grid before all six are done.
GRID = Grid(
    domains=("mountain-car",),
    searchers=(Component("neat"),),
    allocators=(Component("uniform"), Component("ie")),
    seeds=(0, 1, 2),
    population=20,
    generations=40,
    episodes_per_generation=3000,
    champion_episodes=10,
)


def flags(allocators=("uniform", "ie"), seeds=3):
    """The command line of GRID, or of another number of seeds and allocators."""
    out = ["--domain", "mountain-car", "--allocator", *allocators, "--seeds", str(seeds)]
    out += ["--population", "20", "--generations", "40", "--episodes-per-generation", "3000"]
    return [*out, "--champion-episodes", "10", "--no-progress"]


FLAGS = flags()
# Runs long enough (about 2 s each with the compiled loop) that a worker killed after
# its run's first generation is still busy with it; argparse takes the last value.
LONG_RUNS = ["--generations", "100"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    run_grid(GRID.configs(), out, SerialBackend())
    return without_timing(snapshot(out))


def runs_only(tree):
    """The run folders' files (the marker, lock and grid file of the folder aside)."""
    return {k: v for k, v in tree.items() if "/" in k or v == "dir"}


def start_grid(out: Path, backend: str, workers: int = 2, *more: str) -> subprocess.Popen:
    command = [sys.executable, "-m", "evalloc.cli", "grid", *FLAGS, "--out", str(out)]
    command += ["--backend", backend, "--workers", str(workers), *more]
    return subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, to signal it as a whole
        preexec_fn=default_sigint,
        env=with_events(out),
    )


def with_events(out: Path) -> dict[str, str]:
    """The environment of a grid whose workers announce their events beside ``out``."""
    return {**os.environ, EVENTS_ENV: str(events_file(out))}


def events_file(out: Path) -> Path:
    return out.parent / f"{out.name}-events.jsonl"


def default_sigint() -> None:
    """Give the grid Ctrl-C's default action even when the tests were started with
    SIGINT ignored (a background job of a non-interactive shell is): Python then
    installs no KeyboardInterrupt handler, rightly, and SIGINT would do nothing."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def processes():
    """(pid, parent pid, command line) of every process (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except (OSError, ValueError, IndexError):
                continue
            out.append((int(entry.name), ppid, cmdline))
    return out


def descendants(root: int) -> set[int]:
    """Every process below ``root`` (parent links of /proc): with the suite on several
    cores, another test's Ray workers may be running too, and they are not this grid's."""
    children: dict[int, list[int]] = {}
    for pid, ppid, _ in processes():
        children.setdefault(ppid, []).append(pid)
    found: set[int] = set()
    todo = [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def ray_runs_below(root: int) -> list[int]:
    """The pids of the Ray workers below ``root`` busy with a run."""
    mine = descendants(root)
    return [p for p, _, cmd in processes() if cmd.startswith("ray::execute_run") and p in mine]


def worker_events(path: Path) -> list[dict]:
    """The events the grid's workers announced so far (a line being written is left out)."""
    if not path.exists():
        return []
    lines = path.read_text().split("\n")[:-1]  # the last piece is unfinished or empty
    return [json.loads(line) for line in lines]


def busy_worker(events: Path, out: Path, run: str = "", skip: frozenset = frozenset()):
    """The pid of a worker in the middle of a run (one whose name contains ``run``): it
    announced a generation of it, and the run's folder is not written yet. None if no
    worker is so far."""
    for e in reversed(worker_events(events)):
        if e["event"] == "generation" and run in e["run"] and e["pid"] not in skip:
            if not (out / e["run"] / "summary.json").exists():
                return e["pid"]
    return None


def finished_runs(out: Path) -> int:
    return len(list(out.glob("*/summary.json"))) if out.exists() else 0


def wait_for(condition, timeout: float = 240.0, driver: subprocess.Popen | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if driver is not None and driver.poll() is not None:
            pytest.fail(f"the grid ended early: {driver.communicate()}")
        time.sleep(0.05)
    pytest.fail("timed out")


def in_group(pgid: int) -> list[int]:
    alive = []
    for pid, _, _ in processes():
        try:
            if (
                os.getpgid(pid) == pgid
                and "Z" not in Path(f"/proc/{pid}/stat").read_text().split()[2]
            ):
                alive.append(pid)
        except (OSError, IndexError):
            pass
    return alive


def test_a_killed_process_worker_is_replaced_and_its_run_redone(tmp_path, reference):
    out = tmp_path / "g"
    driver = start_grid(out, "processes", 2)
    wait_for(lambda: finished_runs(out) >= 1, driver=driver)
    victim = wait_for(lambda: busy_worker(events_file(out), out), driver=driver)
    os.kill(victim, signal.SIGKILL)
    _, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err
    assert "died (killed by SIGKILL); running it again (attempt 2 of 3)" in err, err
    assert runs_only(without_timing(snapshot(out))) == runs_only(reference)


def test_the_lost_run_is_the_one_its_worker_was_running(tmp_path):
    # One worker runs the grid in order; uniform runs all take about as long (an IE
    # run in mountain car can end in a fraction of that).
    out = tmp_path / "g"
    command = [sys.executable, "-m", "evalloc.cli", "grid", *flags(("uniform",), 4)]
    command += ["--out", str(out), "--backend", "processes", "--workers", "1"]
    command += LONG_RUNS
    driver = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=with_events(out)
    )
    # The worker has moved on to the grid's second run, seed 1, and is busy with it.
    victim = wait_for(lambda: busy_worker(events_file(out), out, "_s1_"), driver=driver)
    os.kill(victim, signal.SIGKILL)
    _, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err
    assert "the worker process running mountain-car neat+uniform seed 1 died" in err, err


def test_a_run_that_keeps_losing_its_worker_fails_the_grid(tmp_path):
    out = tmp_path / "g"
    command = [sys.executable, "-m", "evalloc.cli", "grid", *flags(("uniform",), 1)]
    command += ["--out", str(out), "--backend", "processes", "--workers", "1", *LONG_RUNS]
    driver = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=with_events(out)
    )
    # Each worker is killed in the middle of the run (after a generation of it), so every
    # death is the run's loss, until the grid gives up.
    killed: set[int] = set()
    while driver.poll() is None and len(killed) < 8:
        victim = busy_worker(events_file(out), out, skip=frozenset(killed))
        if victim is not None:
            try:
                os.kill(victim, signal.SIGKILL)
            except ProcessLookupError:  # its pool was already stopped
                pass
            killed.add(victim)
        time.sleep(0.05)
    _, err = driver.communicate(timeout=300)
    assert driver.returncode == 1, err
    assert "giving up" in err and "Traceback" not in err, err


@pytest.mark.parametrize("backend", ["serial", "processes"])
@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT", "SIGTERM to the group"])
def test_a_signal_stops_the_grid_cleanly_and_it_resumes(tmp_path, reference, backend, how):
    out = tmp_path / "g"
    driver = start_grid(out, backend, 2)
    wait_for(lambda: finished_runs(out) >= 1, driver=driver)
    number = signal.SIGINT if how == "SIGINT" else signal.SIGTERM
    if how.endswith("group"):
        os.killpg(driver.pid, number)
    else:
        os.kill(driver.pid, number)
    _, err = driver.communicate(timeout=120)
    assert driver.returncode == (130 if number == signal.SIGINT else 143), err
    stopped = "interrupted" if number == signal.SIGINT else "terminated (SIGTERM)"
    assert f"evalloc: {stopped}; finished runs are saved" in err, err
    assert "Traceback" not in err, err
    wait_for(lambda: not in_group(driver.pid), timeout=15)  # no worker left behind
    done = finished_runs(out)
    assert 1 <= done < len(GRID.configs())
    outcome = run_grid(GRID.configs(), out, SerialBackend())
    assert outcome.reused == done
    assert runs_only(without_timing(snapshot(out))) == runs_only(reference)


@pytest.mark.slow
def test_a_killed_ray_worker_is_retried(tmp_path, reference):
    if not os.environ.get("CI"):
        pytest.importorskip("ray")
    out = tmp_path / "g"
    driver = start_grid(out, "ray", 2)
    wait_for(lambda: finished_runs(out) >= 1, timeout=300, driver=driver)
    victim = wait_for(lambda: ray_runs_below(driver.pid), driver=driver)[0]
    os.kill(victim, signal.SIGKILL)
    _, err = driver.communicate(timeout=300)
    assert driver.returncode == 0, err
    assert "the Ray worker running" in err and "running it again (attempt 2 of 3)" in err, err
    assert runs_only(without_timing(snapshot(out))) == runs_only(reference)


RAY_OWN_BUG = "You have likely discovered a bug in Ray"


@pytest.mark.slow
def test_sigterm_stops_a_ray_grid_cleanly(tmp_path, reference):
    if not os.environ.get("CI"):
        pytest.importorskip("ray")
    for attempt in range(2):
        out = tmp_path / f"g{attempt}"
        driver = start_grid(out, "ray", 2)
        wait_for(lambda: finished_runs(out) >= 1, timeout=300, driver=driver)  # noqa: B023
        os.kill(driver.pid, signal.SIGTERM)
        _, err = driver.communicate(timeout=120)
        # Ray 2.61's core worker sometimes aborts on a task that completes while the
        # driver shuts down ("Check failed: ... Tried to complete task that was not
        # pending"), a failure inside Ray that it reports as its own bug: try once more.
        # Any other outcome is evalloc's and is judged below.
        if driver.returncode == 143 or RAY_OWN_BUG not in err:
            break
    assert driver.returncode == 143, err
    assert "terminated (SIGTERM); finished runs are saved" in err, err
    run_grid(GRID.configs(), out, SerialBackend())
    assert runs_only(without_timing(snapshot(out))) == runs_only(reference)
