"""load_results: every run as a row, generations as rows, episodes on request."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from evalloc.experiments import load_results
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult
from evalloc.experiments.storage import write_run


def _write(results, allocator, seed, params=()):
    config = RunConfig(
        domain="mountain-car",
        searcher="neat",
        allocator=allocator,
        seed=seed,
        population=4,
        generations=2,
        episodes_per_generation=10,
        champion_episodes=3,
        allocator_params=params,
    )
    rng = np.random.default_rng(seed)
    returns = -100.0 + rng.standard_normal(20)
    result = RunResult(
        config=config,
        returns=returns,
        choices=(np.arange(20) % 4).astype(np.int32),
        champion_returns=np.array([-50.0, -51.0, -52.0]),
        generations=[
            {"generation": g, "mean_return": float(returns[g * 10 : g * 10 + 10].mean())}
            for g in range(2)
        ],
        champion=None,
        wall_seconds=1.5,
        generation_wall_seconds=[0.5, 1.0],
    )
    return write_run(result, results / config.folder_name)


@pytest.fixture
def results(tmp_path):
    for seed in (0, 1):
        _write(tmp_path, "uniform", seed)
        _write(tmp_path, "ie", seed, (("alpha", 20.0),))
    return tmp_path


def test_one_row_per_run_with_every_field_and_the_summary(results):
    runs = load_results(results)
    assert isinstance(runs, pd.DataFrame) and len(runs) == 4
    for column in (
        "domain",
        "searcher",
        "allocator",
        "seed",
        "population",
        "generations",
        "episodes_per_generation",
        "champion_episodes",
        "searcher_params",
        "allocator_params",
        "prior",
        "prior_params",
        "episode_workers",
        "folder",
        "online_mean_return",
        "champion_mean_return",
        "episodes",
        "wall_seconds",
        "code_commit",
        "config_digest",
        "evalloc_version",
    ):
        assert column in runs.columns, column
    ie = runs[runs.allocator == "ie"]
    assert ie["allocator_params.alpha"].tolist() == [20.0, 20.0]
    assert ie.allocator_params.iloc[0] == {"alpha": 20.0}
    summary = json.loads((results / ie.folder.iloc[0] / "summary.json").read_text())
    assert ie.online_mean_return.iloc[0] == summary["online_mean_return"]
    assert runs.groupby("allocator").seed.count().to_dict() == {"ie": 2, "uniform": 2}


def test_without_pandas_the_same_rows_as_records(results):
    records = load_results(results, frame=False)
    frame = load_results(results, frame=True)
    assert isinstance(records, list) and len(records) == 4
    assert [r["folder"] for r in records] == frame.folder.tolist()
    assert records[0]["champion_mean_return"] == pytest.approx(-51.0)


def test_generations_and_episodes_on_request(results):
    gens = load_results(results, table="generations")
    assert len(gens) == 8 and gens.generation.tolist() == [0, 1] * 4
    assert gens.wall_seconds.tolist() == [0.5, 1.0] * 4
    runs = load_results(results, episodes=True)
    returns = runs.returns.iloc[0]
    assert returns.shape == (20,)
    assert gens.mean_return.iloc[0] == pytest.approx(returns[:10].mean())
    assert runs.choices.iloc[0].dtype == np.int32 and runs.champion_returns.iloc[0].shape == (3,)


def test_a_corrupt_run_is_left_out_with_a_warning_and_bad_arguments_are_refused(results, tmp_path):
    victim = sorted(results.glob("*/returns.npy"))[0]
    victim.write_bytes(b"not an array")
    with pytest.warns(UserWarning, match="1 run folder"):
        assert len(load_results(results)) == 3
    with pytest.raises(ValueError, match="table must be one of runs, generations"):
        load_results(results, table="episodes")
    with pytest.raises(ValueError, match="per-episode arrays to the runs table only"):
        load_results(results, table="generations", episodes=True)
    with pytest.raises(ValueError, match="does not exist"):
        load_results(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no finished runs"):
        load_results(tmp_path / "empty")


def test_the_reports_runs_csv_is_the_runs_table(results, tmp_path):
    """runs.csv is written from load_results' rows: the two agree on every run."""
    import csv

    from evalloc.experiments.report import write_report

    write_report(results, tmp_path / "report")
    with open(tmp_path / "report" / "runs.csv", newline="") as f:
        written = {row["folder"]: row for row in csv.DictReader(f)}
    table = load_results(results, frame=False)
    assert len(written) == len(table) == 4
    for row in table:
        csv_row = written[row["folder"]]
        for column in ("domain", "searcher", "allocator", "seed", "population", "generations"):
            assert csv_row[column] == str(row[column]), column
        assert json.loads(csv_row["allocator_params"]) == row["allocator_params"]
        assert float(csv_row["online_mean_return"]) == row["online_mean_return"]
        assert float(csv_row["champion_mean_return"]) == row["champion_mean_return"]
        assert csv_row["code_commit"] == str(row["code_commit"])
