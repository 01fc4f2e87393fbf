"""Run configurations and grids: identity, validation, expansion."""

import json

import numpy as np
import pytest

from evalloc.experiments.config import RunConfig
from evalloc.experiments.grid import Component, Grid, paper_protocol, reduced_protocol
from evalloc.paper import recorded_settings


def config(**changes):
    base = dict(domain="mountain-car", searcher="neat", allocator="softmax", seed=3)
    base.update(changes)
    return RunConfig(**base)


def test_folder_name_is_a_readable_slug_and_a_hash_of_the_canonical_json():
    c = config(allocator_params={"tau": 50.0})
    assert c.folder_name.startswith("mountain-car_neat_softmax_s3_")
    assert c.folder_name == config(allocator_params={"tau": 50.0}).folder_name
    assert c.folder_name != config(allocator_params={"tau": 51.0}).folder_name
    assert c.folder_name != config(allocator_params={"tau": 50.0}, seed=4).folder_name
    assert c.folder_name != config(allocator_params={"tau": 50.0}, generations=99).folder_name
    assert json.loads(c.canonical_json())["allocator_params"] == {"tau": 50.0}


def test_parameter_order_does_not_matter_and_configs_are_hashable():
    a = config(allocator_params={"alpha": 20.0, "std_estimate": "pooled"})
    b = config(allocator_params={"std_estimate": "pooled", "alpha": 20.0})
    assert a == b and hash(a) == hash(b) and a.digest == b.digest


def test_round_trip_through_json():
    c = config(searcher_params={"weight_mutation_power": 0.005}, champion_episodes=0)
    assert RunConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    listed = config(searcher="cma", searcher_params={"hidden": [16, 8]})
    assert dict(listed.searcher_params) == {"hidden": (16, 8)}
    assert RunConfig.from_dict(json.loads(json.dumps(listed.to_dict()))) == listed


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"seed": -1}, "seed"),
        ({"population": 0}, "population"),
        ({"generations": 1.5}, "generations"),
        ({"episodes_per_generation": True}, "episodes_per_generation"),
        ({"champion_episodes": -1}, "champion_episodes"),
        ({"domain": ""}, "domain"),
        ({"allocator_params": {"tau": {"a": 1}}}, "tau"),
        ({"allocator_params": {"tau": [1, [2]]}}, "tau"),
        ({"allocator_params": {"tau": float("nan")}}, "finite"),
    ],
)
def test_invalid_configs_say_what_is_wrong(changes, message):
    with pytest.raises(ValueError, match=message):
        config(**changes)


def test_from_dict_rejects_unknown_and_missing_keys():
    with pytest.raises(ValueError, match="unknown"):
        RunConfig.from_dict({**config().to_dict(), "colour": "red"})
    with pytest.raises(ValueError, match="incomplete"):
        RunConfig.from_dict({"domain": "mountain-car"})


def test_seeds_are_deterministic_and_independent_streams():
    rng_a, loop_a = config().seeds()
    rng_b, loop_b = config().seeds()
    assert loop_a == loop_b
    assert rng_a.integers(1 << 60) == rng_b.integers(1 << 60)
    assert config(seed=4).seeds()[1] != loop_a
    assert isinstance(rng_a, np.random.Generator)


def test_paper_protocol_is_the_papers_experiment():
    grid = paper_protocol()
    configs = grid.configs()
    assert len(configs) == 2 * 4 * 25
    assert {c.generations for c in configs} == {100}
    assert {c.episodes_per_generation for c in configs} == {10_000}
    assert {c.population for c in configs} == {100}
    assert {c.champion_episodes for c in configs} == {1000}
    params = {(c.domain, c.allocator): dict(c.allocator_params) for c in configs}
    assert params["mountain-car", "softmax"] == {"tau": 50.0}
    assert params["scheduling", "softmax"] == {"tau": 500.0}
    assert params["scheduling", "egreedy"] == {"epsilon": 0.25}
    assert params["mountain-car", "ie"] == {"alpha": 20.0}
    assert params["mountain-car", "uniform"] == {}
    # Seed-major: the first eight runs are seed 0 of every method.
    assert {c.seed for c in configs[:8]} == {0}
    assert len(set(configs)) == len(configs)
    assert len(reduced_protocol().configs()) < len(configs)


def test_components_take_paper_defaults_explicit_params_and_domain_overrides():
    assert Component("softmax").params_for("scheduling") == {"tau": 500.0}
    assert Component("softmax", params={}).params_for("scheduling") == {}
    c = Component("softmax", domain_params=(("scheduling", {"tau": 300}),))
    assert c.params_for("scheduling") == {"tau": 300}
    assert c.params_for("mountain-car") == recorded_settings("softmax", "mountain-car")


def test_grid_round_trips_through_json_and_validates():
    data = {
        "domains": ["mountain-car"],
        "searchers": ["neat"],
        "allocators": ["uniform", {"name": "softmax", "params": {"tau": 10}}],
        "seeds": 2,
        "generations": 3,
        "episodes_per_generation": 40,
        "population": 10,
        "champion_episodes": 5,
    }
    grid = Grid.from_dict(data)
    assert len(grid.configs()) == 4
    assert Grid.from_dict(json.loads(json.dumps(grid.to_dict()))) == grid
    with pytest.raises(ValueError, match="unknown grid keys"):
        Grid.from_dict({**data, "gens": 3})
    with pytest.raises(ValueError, match="same run twice"):
        Grid.from_dict({**data, "allocators": ["uniform", "uniform"]})
    with pytest.raises(ValueError, match="seeds"):
        Grid.from_dict({**data, "seeds": 0})
    with pytest.raises(ValueError, match="needs"):
        Grid.from_dict({"domains": ["mountain-car"]})
