"""Run folders: open formats, atomic writes, verification of every file."""

import json

import numpy as np
import pytest

from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult
from evalloc.experiments.storage import (
    CorruptRunError,
    NotOwnedError,
    check_run_folder,
    find_runs,
    locked_results,
    verify_run,
    write_run,
)

CONFIG = RunConfig(
    domain="mountain-car",
    searcher="neat",
    allocator="softmax",
    seed=1,
    population=4,
    generations=2,
    episodes_per_generation=5,
    champion_episodes=3,
    allocator_params={"tau": 50.0},
)


def fake_result(config=CONFIG, wall=1.5):
    rng = np.random.default_rng(config.seed)
    return RunResult(
        config=config,
        returns=-rng.integers(50, 200, size=config.episodes).astype(np.float64),
        choices=rng.integers(0, config.population, size=config.episodes).astype(np.int32),
        champion_returns=-rng.integers(50, 60, size=config.champion_episodes).astype(np.float64),
        generations=[
            {"generation": g, "mean_return": -100.0 + g / 3, "best_index": 1, "info_n_species": 2.0}
            for g in range(config.generations)
        ],
        champion={"weights": np.array([0.1, -0.2]), "n_inputs": np.asarray(2)},
        wall_seconds=wall,
        generation_wall_seconds=[wall / 2, wall],
    )


def data_files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.name != "summary.json"}


def test_write_then_verify_round_trip(tmp_path):
    result = fake_result()
    run = write_run(result, tmp_path / CONFIG.folder_name)
    again = verify_run(run.folder, expected=CONFIG)
    assert again.config == CONFIG
    np.testing.assert_array_equal(again.returns(), result.returns)
    np.testing.assert_array_equal(again.choices(), result.choices)
    assert again.choices().dtype == np.int32
    np.testing.assert_array_equal(again.champion_returns(), result.champion_returns)
    assert float(again.generations()[1]["mean_return"]) == -100.0 + 1 / 3  # exact round trip
    summary = json.loads((run.folder / "summary.json").read_text())
    for key in ("online_mean_return", "champion_mean_return", "episodes", "wall_seconds"):
        assert key in summary
    assert summary["episodes"] == CONFIG.episodes
    assert summary["online_mean_return"] == pytest.approx(result.returns.mean())
    assert json.loads((run.folder / "champion.json").read_text())["weights"] == [0.1, -0.2]
    # Nothing but the run's files: no temporary debris.
    assert sorted(p.name for p in tmp_path.iterdir()) == [CONFIG.folder_name]


def test_files_are_byte_identical_whatever_the_timing(tmp_path):
    a = write_run(fake_result(wall=1.0), tmp_path / "a")
    b = write_run(fake_result(wall=9.0), tmp_path / "b")
    assert data_files(a.folder) == data_files(b.folder)
    sa, sb = (json.loads((r.folder / "summary.json").read_text()) for r in (a, b))
    for s in (sa, sb):
        s.pop("wall_seconds"), s.pop("generation_wall_seconds")
    assert sa == sb


def test_arrays_load_without_pickle(tmp_path):
    run = write_run(fake_result(), tmp_path / "run")
    for name in ("returns.npy", "choices.npy", "champion_returns.npy"):
        np.load(run.folder / name, allow_pickle=False)


def test_rewriting_replaces_a_stale_folder_evalloc_wrote(tmp_path):
    folder = tmp_path / "run"
    write_run(fake_result(), folder)
    (folder / "summary.json").unlink()
    (folder / "returns.npy").unlink()
    write_run(fake_result(), folder)
    verify_run(folder, expected=CONFIG)
    names = ".evalloc-run config.json returns.npy choices.npy champion_returns.npy"
    names += " generations.csv champion.json summary.json"
    assert sorted(p.name for p in folder.iterdir()) == sorted(names.split())
    # Bytes evalloc did not write are never replaced, even under a run file's name.
    (folder / "summary.json").unlink()
    (folder / "returns.npy").write_bytes(b"half written")
    with pytest.raises(NotOwnedError, match=r"returns\.npy is not the file evalloc wrote"):
        write_run(fake_result(), folder)
    assert (folder / "returns.npy").read_bytes() == b"half written"


def test_a_half_written_folder_without_the_marker_is_not_replaced(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "returns.npy").write_bytes(b"half written")
    with pytest.raises(NotOwnedError, match=r"returns\.npy was not written by evalloc"):
        write_run(fake_result(), folder)
    assert [p.name for p in folder.iterdir()] == ["returns.npy"]


def corrupt_truncate(folder):
    data = (folder / "returns.npy").read_bytes()
    (folder / "returns.npy").write_bytes(data[: len(data) // 2])


def corrupt_flip(folder):
    data = bytearray((folder / "choices.npy").read_bytes())
    data[-1] ^= 0xFF
    (folder / "choices.npy").write_bytes(bytes(data))


def corrupt_summary_number(folder):
    summary = json.loads((folder / "summary.json").read_text())
    summary["online_mean_return"] += 1.0
    (folder / "summary.json").write_text(json.dumps(summary))


def corrupt_summary_json(folder):
    (folder / "summary.json").write_text('{"format": "evalloc-run/1", "fil')


def corrupt_missing_summary(folder):
    (folder / "summary.json").unlink()


def corrupt_missing_file(folder):
    (folder / "generations.csv").unlink()


def corrupt_config(folder):
    data = json.loads((folder / "config.json").read_text())
    data["seed"] = 2
    (folder / "config.json").write_text(json.dumps(data))


@pytest.mark.parametrize(
    "corrupt",
    [
        corrupt_truncate,
        corrupt_flip,
        corrupt_summary_number,
        corrupt_summary_json,
        corrupt_missing_summary,
        corrupt_missing_file,
        corrupt_config,
    ],
)
def test_any_damage_is_detected(tmp_path, corrupt):
    run = write_run(fake_result(), tmp_path / CONFIG.folder_name)
    corrupt(run.folder)
    with pytest.raises(CorruptRunError):
        verify_run(run.folder, expected=CONFIG)
    runs, rejected = find_runs(tmp_path)
    assert runs == [] and [folder for folder, _ in rejected] == [run.folder]


def test_a_folder_of_another_config_is_not_accepted(tmp_path):
    run = write_run(fake_result(), tmp_path / "run")
    other = RunConfig(**{**CONFIG.to_dict(), "seed": 2})
    with pytest.raises(CorruptRunError, match="expected"):
        verify_run(run.folder, expected=other)


def test_find_runs_skips_temporary_folders(tmp_path):
    write_run(fake_result(), tmp_path / "good")
    write_run(fake_result(), tmp_path / ".tmp-leftover")
    runs, rejected = find_runs(tmp_path)
    assert [r.folder.name for r in runs] == ["good"] and rejected == []


def test_find_runs_reads_a_trash_folder_like_any_other(tmp_path):
    # No evalloc ever wrote `.trash-*` folders (the whole-folder replacement that did
    # never shipped), so such a folder is the user's, searched like any other.
    write_run(fake_result(), tmp_path / ".trash-old" / "run")
    runs, rejected = find_runs(tmp_path)
    assert [r.folder for r in runs] == [tmp_path / ".trash-old" / "run"] and rejected == []


def test_lock_clears_evalloc_debris_and_refuses_files_and_a_second_writer(tmp_path):
    with locked_results(tmp_path):  # an empty folder becomes a results folder
        pass
    dead = 2**22 + 1  # beyond pid_max: no live process
    (tmp_path / f".tmp-grid.json-{dead}-abcd1234").write_text("")  # a killed grid's
    (tmp_path / ".tmp-run-1-abcd1234").mkdir()  # not provably evalloc's: kept
    with locked_results(tmp_path):
        assert not (tmp_path / f".tmp-grid.json-{dead}-abcd1234").exists()
        assert (tmp_path / ".tmp-run-1-abcd1234").is_dir()
        with pytest.raises(ValueError, match="another evalloc process"), locked_results(tmp_path):
            pass
    with locked_results(tmp_path):  # released
        pass
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file"), locked_results(tmp_path / "file"):
        pass


def test_a_first_write_killed_before_its_marker_is_redone(tmp_path):
    # Killed after the run folder and its staging folder were made, before the marker
    # moved in: the folder holds only evalloc's temporary folder (the CI failure of a
    # SIGKILLed processes grid), which is evalloc's to clear and rewrite.
    folder = tmp_path / "run"
    staging = folder / f".tmp-{2**22 + 1}-0123abcd"
    staging.mkdir(parents=True)
    stamp = {"format": "evalloc-staging/1", "folder": staging.name, "pid": 2**22 + 1}
    (staging / ".evalloc-staging").write_text(json.dumps(stamp))
    (staging / "config.json").write_bytes(b'{"partial')
    check_run_folder(folder)
    write_run(fake_result(), folder)
    assert not staging.exists() and (folder / "summary.json").is_file()
    # A user's file beside it still makes evalloc refuse.
    staging.mkdir()
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(NotOwnedError, match=r"notes\.txt"):
        check_run_folder(folder)
