"""The budget in configurations, grids, storage and the command line: old runs keep their
identity, adaptive runs record their generations, bad budgets are refused in one line."""

from __future__ import annotations

import csv
import json

import pytest

from evalloc.cli import main
from evalloc.experiments.config import BUDGETS, RunConfig
from evalloc.experiments.grid import Grid
from evalloc.experiments.runner import run_one
from evalloc.runtime import budget


def test_existing_configurations_keep_their_identity():
    """Digests computed by evalloc before budgets existed (main at 7db6664)."""
    pinned = {
        (): "scheduling_neat_thompson_s7_16bb87e96f",
        (("prior", "lineage"), ("episode_workers", 2)): "scheduling_neat_thompson_s7_56fcce6892",
        (
            ("generations", 3),
            ("episodes_per_generation", 40),
            ("population", 10),
        ): "scheduling_neat_thompson_s7_4395f0f21a",
    }
    for options, folder in pinned.items():
        config = RunConfig("scheduling", "neat", "thompson", seed=7, **dict(options))
        assert config.folder_name == folder
        assert "budget" not in config.to_dict() and "total_episodes" not in config.to_dict()
    given_as_total = RunConfig("scheduling", "neat", "thompson", seed=7, total_episodes=10**6)
    assert given_as_total == RunConfig("scheduling", "neat", "thompson", seed=7)
    assert given_as_total.folder_name == pinned[()]


def test_an_adaptive_configuration_round_trips_and_names_its_budget():
    config = RunConfig(
        "mountain-car", "cma", "ie", seed=1, budget="adaptive", total_episodes=16_000
    )
    data = config.to_dict()
    assert data["budget"] == "adaptive" and data["total_episodes"] == 16_000
    assert "generations" not in data
    assert config.generations is None and config.episodes == 16_000
    assert config.max_generations == 16_000 // config.population
    assert RunConfig.from_dict(json.loads(config.canonical_json())) == config
    assert config.digest != RunConfig("mountain-car", "cma", "ie", seed=1).digest
    assert BUDGETS == budget.BUDGETS


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"budget": "adaptive"}, "needs total_episodes"),
        ({"budget": "adaptive", "total_episodes": 500, "generations": 2}, "not generations"),
        ({"total_episodes": 15_000}, "to be a multiple"),
        ({"total_episodes": 30_000, "generations": 2}, "contradicts"),
        ({"budget": "often", "total_episodes": 5}, "budget must be one of"),
    ],
)
def test_contradictory_budgets_are_refused_in_one_line(options, message):
    with pytest.raises(ValueError, match=message) as err:
        RunConfig("mountain-car", "neat", "ie", seed=0, **options)
    assert "\n" not in str(err.value)


def test_a_grid_spec_takes_the_budget():
    grid = Grid.from_dict(
        {
            "domains": ["mountain-car"],
            "searchers": ["cma"],
            "allocators": ["ie", "thompson"],
            "seeds": 2,
            "population": 10,
            "episodes_per_generation": 50,
            "budget": "adaptive",
            "total_episodes": 400,
        }
    )
    assert all(c.budget == "adaptive" and c.episodes == 400 for c in grid.configs())
    assert grid.episodes == 4 * 400
    assert Grid.from_dict(grid.to_dict()) == grid


def test_an_adaptive_run_stores_each_generations_episodes(tmp_path):
    config = RunConfig(
        "scheduling",
        "cma",
        "thompson",
        seed=0,
        population=10,
        episodes_per_generation=60,
        champion_episodes=5,
        budget="adaptive",
        total_episodes=305,
    )
    run = run_one(config, tmp_path / "run").run
    with open(run.folder / "generations.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sum(int(r["episodes"]) for r in rows) == 305
    assert run.summary["generations"] == len(rows)
    assert run.summary["episodes"] == 305


def run_cli(args, capsys):
    try:
        status = main(args)
    except SystemExit as exit_info:
        status = exit_info.code
    return status, capsys.readouterr()


def test_the_cli_runs_an_adaptive_budget_and_refuses_bad_ones(tmp_path, capsys):
    base = ["run", "--domain", "mountain-car", "--searcher", "es", "--allocator", "ie"]
    base += ["--population", "10", "--episodes-per-generation", "50", "--champion-episodes", "5"]
    base += ["--no-progress"]
    out = tmp_path / "ok"
    status, captured = run_cli(
        [*base, "--budget", "adaptive", "--total-episodes", "333", "--out", str(out)], capsys
    )
    assert status == 0, captured.err
    assert json.loads(captured.out)["episodes"] == 333
    summary = json.loads((out / "summary.json").read_text())
    assert summary["generations"] >= 1
    refused = [
        (["--budget", "adaptive"], "needs total_episodes"),
        (["--budget", "adaptive", "--total-episodes", "9"], "at least one generation's warm-up"),
        (["--budget", "adaptive", "--total-episodes", "300", "--generations", "3"], "not gen"),
        (["--total-episodes", "75"], "to be a multiple"),
    ]
    for extra, message in refused:
        target = tmp_path / "refused"
        status, captured = run_cli([*base, *extra, "--out", str(target)], capsys)
        assert status == 2, (extra, captured.err)
        assert message in captured.err and "Traceback" not in captured.err
        assert len(captured.err.strip().splitlines()) == 1, captured.err
        assert not (target / "returns.npy").exists()


def test_the_grid_command_takes_the_budget_from_flags_and_spec(tmp_path, capsys):
    spec = tmp_path / "grid.json"
    spec.write_text(
        json.dumps(
            {
                "domains": ["scheduling"],
                "searchers": ["pgpe"],
                "allocators": ["uniform"],
                "seeds": 1,
                "population": 10,
                "episodes_per_generation": 40,
                "champion_episodes": 0,
            }
        )
    )
    args = ["grid", "--spec", str(spec), "--backend", "serial", "--no-progress"]
    status, captured = run_cli(
        [*args, "--budget", "adaptive", "--total-episodes", "200", "--out", str(tmp_path / "g")],
        capsys,
    )
    assert status == 0, captured.err
    configs = [json.loads(p.read_text()) for p in (tmp_path / "g").glob("*/config.json")]
    assert [(c["budget"], c["total_episodes"]) for c in configs] == [("adaptive", 200)]
