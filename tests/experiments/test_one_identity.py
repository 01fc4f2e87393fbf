"""One experiment, one identity: ``evalloc run`` and ``evalloc grid`` build the same
configuration (and so the same folder) from the same arguments, reading the paper's
settings from :mod:`evalloc.paper` alike."""

from __future__ import annotations

import json

import pytest

from evalloc import paper
from evalloc.cli import main
from evalloc.experiments.config import RunConfig
from evalloc.experiments.grid import Component, paper_protocol

# The example: before, the grid wrote searcher_params {} and the run
# {"weight_mutation_power": 0.005}, the same returns in two folders.
SIZES = ["--generations", "1", "--episodes-per-generation", "200", "--population", "10"]
SIZES += ["--champion-episodes", "0"]


def test_run_and_grid_give_one_identity_and_one_folder(tmp_path, capsys):
    grid_out = tmp_path / "grid"
    args = ["--domain", "mountain-car", "--searcher", "neat", "--allocator", "softmax"]
    assert main(["grid", *args, "--seeds", "1", *SIZES, "--out", str(grid_out)]) == 0
    (folder,) = [p for p in grid_out.iterdir() if p.is_dir() and p.name.startswith("mountain")]
    grid_config = json.loads((folder / "config.json").read_text())

    run_out = tmp_path / "run"
    assert main(["run", *args, "--seed", "0", *SIZES, "--out", str(run_out), "--no-progress"]) == 0
    run_config = json.loads((run_out / "config.json").read_text())
    assert run_config == grid_config
    assert RunConfig.from_dict(run_config).folder_name == folder.name
    # The same run: returns bit for bit the same.
    assert (run_out / "returns.npy").read_bytes() == (folder / "returns.npy").read_bytes()
    capsys.readouterr()
    # And each command resumes the other's: `run` into the grid's folder reuses it.
    assert main(["run", *args, "--seed", "0", *SIZES, "--out", str(folder), "--no-progress"]) == 0
    assert "already holds this finished run" in capsys.readouterr().err


@pytest.mark.parametrize("domain", paper.DOMAINS)
@pytest.mark.parametrize("allocator", [*paper.ALLOCATORS, "thompson"])
def test_the_grid_and_the_presets_record_the_papers_settings_from_paper_py(domain, allocator):
    recorded = Component(allocator).params_for(domain)
    assert recorded == paper.recorded_settings(allocator, domain)
    assert recorded == paper.settings(allocator, domain)  # allocators: recorded as given
    # NEAT's weight mutation power is applied by make_searcher, so not recorded.
    assert Component("neat").params_for(domain) == {}
    assert paper.settings("neat", domain)


def test_the_presets_take_their_sizes_from_paper_py():
    (config, *_) = paper_protocol().configs()
    assert {k: getattr(config, k) for k in paper.SIZES} == paper.SIZES
    assert len(paper_protocol().seeds) == paper.RUNS
    bare = RunConfig(domain="mountain-car", searcher="neat", allocator="uniform", seed=0)
    assert {k: getattr(bare, k) for k in paper.SIZES} == paper.SIZES


@pytest.mark.parametrize(
    "flags",
    [
        "--domain mountain-car --searcher neat --allocator softmax",
        "--domain scheduling --searcher cma --allocator ie --param alpha=10 "
        "--searcher-param sigma0=0.3 --generations 3",
        "--domain mountain-car --allocator thompson --budget adaptive --total-episodes 400 "
        "--episodes-per-generation 100",
        "--domain mountain-car --allocator egreedy --prior lineage "
        "--prior-param heritability=0.3 --episode-workers 3",
    ],
    ids=["defaults", "params-and-sizes", "adaptive-budget", "options"],
)
def test_run_and_grid_flags_build_the_same_configuration(flags):
    # The command line becomes a configuration in one module (evalloc.cli.configs):
    # `run` and a one-seed `grid` of the same flags give the same RunConfig.
    from evalloc.cli import build_parser
    from evalloc.cli.configs import grid_from_args, run_from_args

    parser = build_parser()
    run = run_from_args(parser.parse_args(["run", *flags.split(), "--seed", "0", "--out", "r"]))
    grid = grid_from_args(parser.parse_args(["grid", *flags.split(), "--seeds", "1", "--out", "g"]))
    (config,) = grid.configs()
    assert run == config and run.folder_name == config.folder_name
