"""Each check runs once on one path: ``evalloc run`` (new, finished, redone, replaced),
``evalloc grid`` and a resumed grid probe the folder for writing once, check the
results folder once, refuse a run inside a run once, and verify and prove each run
folder once (its files are read and checksummed once) when deciding whether to keep,
redo or refuse it; the write reuses that proof.

A run folder changed by hand between the check and the write is proven afresh at the
write, and refused as before."""

from __future__ import annotations

import json
import pkgutil
from importlib import import_module

import pytest

import evalloc.experiments.runner as runner
import evalloc.experiments.storage as storage
from evalloc.cli import main
from evalloc.experiments.config import RunConfig
from evalloc.experiments.progress import Progress
from evalloc.experiments.storage import NotOwnedError

TINY = ["--population", "6", "--generations", "2", "--episodes-per-generation", "30"]
TINY += ["--champion-episodes", "5", "--no-progress"]
CHECKS = (
    "check_writable",
    "check_results_folder",
    "refuse_inside_a_run",
    "verify_run",
    "check_run_folder",
    "write_run",  # the write that proves its folder again
)
MODULES = [runner, storage] + [
    import_module(f"{storage.__name__}.{m.name}") for m in pkgutil.iter_modules(storage.__path__)
]


@pytest.fixture
def counted(monkeypatch):
    """Counts of the checks' calls, however they are imported."""
    calls = dict.fromkeys(CHECKS, 0)
    for name in CHECKS:
        real = getattr(storage, name)

        def counting(*args, _real=real, _name=name, **kwargs):
            calls[_name] += 1
            return _real(*args, **kwargs)

        for module in MODULES:
            if getattr(module, name, None) is real:
                monkeypatch.setattr(module, name, counting)

    def reset():
        calls.update(dict.fromkeys(CHECKS, 0))

    return calls, reset


def _run(out, seed="0", *extra):
    args = ["run", "--domain", "mountain-car", "--allocator", "uniform", "--seed", seed]
    return main([*args, *TINY, "--out", str(out), *extra])


def _grid(out):
    args = ["grid", "--domain", "mountain-car", "--searcher", "neat"]
    args += ["--allocator", "uniform", "--seeds", "2", "--backend", "serial"]
    return main([*args, *TINY, "--out", str(out)])


def _once(**more):
    """Every check once, but those given (write_run: never on these paths)."""
    base = dict.fromkeys(CHECKS, 1)
    base.update(check_results_folder=0, write_run=0)
    base.update(more)
    return base


def test_a_new_run_checks_everything_once(tmp_path, counted):
    calls, _ = counted
    assert _run(tmp_path / "one") == 0
    assert calls == _once()


def test_a_finished_run_is_verified_once_and_not_proven(tmp_path, counted):
    calls, reset = counted
    assert _run(tmp_path / "one") == 0
    reset()
    assert _run(tmp_path / "one") == 0  # reused: already finished
    assert calls == _once(check_run_folder=0)


def test_a_damaged_run_is_verified_and_proven_once_before_it_is_redone(tmp_path, counted):
    calls, reset = counted
    assert _run(tmp_path / "one") == 0
    (tmp_path / "one" / "returns.npy").unlink()
    reset()
    assert _run(tmp_path / "one") == 0
    assert calls == _once()  # before: verified three times, proven twice


def test_another_finished_run_is_verified_once(tmp_path, counted, capsys):
    calls, reset = counted
    assert _run(tmp_path / "one") == 0
    reset()
    assert _run(tmp_path / "one", "1") == 2  # another configuration: refused without --force
    assert "--force" in capsys.readouterr().err
    assert calls == _once(check_run_folder=0)
    reset()
    assert _run(tmp_path / "one", "1", "--force") == 0
    assert calls == _once()


def test_a_grid_and_its_resume_check_the_folder_once_and_each_run_once(tmp_path, counted):
    calls, reset = counted
    out = tmp_path / "grid"
    assert _grid(out) == 0
    # Each of the two runs verified and proven once; the results folder checked once
    # (refuse_inside_a_run is part of that check).
    assert calls == _once(check_results_folder=1, verify_run=2, check_run_folder=2)
    damaged = next(p for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    (damaged / "returns.npy").unlink()
    reset()
    assert _grid(out) == 0  # resumed: one run kept, one redone
    assert calls == _once(check_results_folder=1, verify_run=2, check_run_folder=1)


class _EditsByHand(Progress):
    """Puts a file of the user's into the run folder after the check, before the run."""

    def __init__(self, folder, name, data):
        self.folder, self.name, self.data = folder, name, data

    def start(self, total, skipped):
        (self.folder / self.name).write_bytes(self.data)


@pytest.mark.parametrize(
    "name, data, message",
    [("returns.npy", b"mine", "is not the file evalloc wrote"), ("notes.txt", b"mine", "notes")],
)
def test_a_run_folder_edited_by_hand_meanwhile_is_proven_again_and_refused(
    tmp_path, counted, name, data, message
):
    calls, reset = counted
    folder = tmp_path / "one"
    assert _run(folder) == 0
    config = RunConfig.from_dict(json.loads((folder / "config.json").read_text()))
    (folder / "returns.npy").unlink()  # a redo is due
    reset()
    with pytest.raises(NotOwnedError, match=message):
        runner.run_one(config, folder, progress=_EditsByHand(folder, name, data))
    assert (folder / name).read_bytes() == data  # the user's file is left as it is
    assert calls["write_run"] == 1 and calls["check_run_folder"] == 2


def test_a_report_checks_its_folder_once_and_a_grid_report_at_both_ends(tmp_path, monkeypatch):
    """``evalloc report`` checks the report folder once; ``grid --report`` checks it
    before its first run and again when it writes, hours later maybe (as a run's folder
    is proven again at its write), and probes ``--out`` once."""
    import evalloc.cli.commands as commands
    import evalloc.experiments.report.writing as writing

    calls = {"check_report_folder": 0, "_out_folder": 0}
    real_check, real_out = storage.check_report_folder, commands._out_folder

    def check(*args, **kwargs):
        calls["check_report_folder"] += 1
        return real_check(*args, **kwargs)

    def out_folder(*args, **kwargs):
        calls["_out_folder"] += 1
        return real_out(*args, **kwargs)

    for module in [storage, writing, commands, *MODULES]:
        if getattr(module, "check_report_folder", None) is real_check:
            monkeypatch.setattr(module, "check_report_folder", check)
    monkeypatch.setattr(commands, "_out_folder", out_folder)
    assert _grid(tmp_path / "g") == 0
    assert main(["report", str(tmp_path / "g"), "--out", str(tmp_path / "r")]) == 0
    assert calls == {"check_report_folder": 1, "_out_folder": 1}
    calls.update(check_report_folder=0, _out_folder=0)
    args = ["grid", "--domain", "mountain-car", "--searcher", "neat", "--allocator", "uniform"]
    args += ["--seeds", "2", "--backend", "serial", *TINY, "--out", str(tmp_path / "h")]
    assert main([*args, "--report"]) == 0
    assert calls == {"check_report_folder": 2, "_out_folder": 1}
