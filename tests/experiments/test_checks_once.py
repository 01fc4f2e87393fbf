"""Each check runs once on one path: ``--out`` is probed for writing once (not by the
CLI and again by ``run_one``), and a run folder is verified once (its files are read
and checksummed once) when deciding whether to keep, redo or refuse it."""

from __future__ import annotations

import pytest

import evalloc.experiments.runner as runner
import evalloc.experiments.storage as storage
from evalloc.cli import main

TINY = ["--population", "6", "--generations", "2", "--episodes-per-generation", "30"]
TINY += ["--champion-episodes", "5", "--no-progress"]


@pytest.fixture
def counted(monkeypatch):
    """Counts of check_writable and verify_run calls, however they are imported."""
    calls = {"check_writable": 0, "verify_run": 0}
    for name in calls:
        real = getattr(storage, name)

        def counting(*args, _real=real, _name=name, **kwargs):
            calls[_name] += 1
            return _real(*args, **kwargs)

        monkeypatch.setattr(storage, name, counting)
        monkeypatch.setattr(runner, name, counting)
    return calls


def _run(out, seed="0", *extra):
    args = ["run", "--domain", "mountain-car", "--allocator", "uniform", "--seed", seed]
    return main([*args, *TINY, "--out", str(out), *extra])


def test_a_new_run_probes_out_once_and_a_finished_one_is_verified_once(tmp_path, counted):
    out = tmp_path / "one"
    assert _run(out) == 0
    assert counted["check_writable"] == 1
    counted.update(check_writable=0, verify_run=0)
    assert _run(out) == 0  # reused: already finished
    assert counted == {"check_writable": 1, "verify_run": 1}


def test_another_finished_run_in_the_folder_is_verified_once(tmp_path, counted, capsys):
    out = tmp_path / "one"
    assert _run(out) == 0
    counted.update(verify_run=0)
    assert _run(out, "1") == 2  # another configuration: refused without --force
    assert "--force" in capsys.readouterr().err
    assert counted["verify_run"] == 1
