"""The compiled generation loop against the readable Python loop: identical records,
allocator states and random streams, for every allocator with a compiled rule, in both
domains."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from evalloc.allocators import make_allocator
from evalloc.allocators.base import EvaluationAllocator
from evalloc.allocators.uniform import Uniform
from evalloc.domains import get_domain
from evalloc.domains.generic import GymDomain
from evalloc.networks import linear_network
from evalloc.runtime import run_inline, run_online
from evalloc.runtime.compiled import GenerationRunner, replay_allocation, replay_episodes
from evalloc.searchers import make_searcher

sys.path.insert(0, str(Path(__file__).parents[1] / "domains"))
from domain_helpers import neat_like_network, random_network

ALLOCATORS = {
    "uniform": {},
    "egreedy": {"epsilon": 0.25},
    "egreedy-greedier": {"epsilon": 0.05},
    "softmax": {"tau": 50.0},
    "ie-own": {"std_estimate": "own"},
    "ie-pooled": {"std_estimate": "pooled"},
    "moss": {},
    "ada-ucb": {},
    "kg": {},
    "thompson": {},
    "thompson-moss": {"clip": "moss"},
    "thompson-plain": {"clip": None},
    "moderated-ie": {},
}
TAU = {"mountain-car": 50.0, "scheduling": 500.0}


def allocator(name: str, domain_name: str) -> EvaluationAllocator:
    params = dict(ALLOCATORS[name])
    if "tau" in params:
        params["tau"] = TAU[domain_name]
    return make_allocator(
        name if name in ("ada-ucb", "moderated-ie") else name.split("-")[0], **params
    )


def policies(domain_name: str, rng: np.random.Generator, k: int) -> list:
    """A mixed population: NEAT-like networks with hidden nodes, random graphs, linear."""
    domain = get_domain(domain_name)
    n_in, n_out = domain.n_inputs, domain.n_outputs
    nets = []
    for i in range(k):
        if i % 3 == 0:
            nets.append(neat_like_network(rng, n_in, n_out, int(rng.integers(0, 4)), 2.0))
        elif i % 3 == 1:
            nets.append(random_network(rng, n_in, n_out, int(rng.integers(0, 4))))
        else:
            nets.append(linear_network(rng.normal(size=n_out * (n_in + 1)), n_in, n_out))
    return nets


def allocator_state(alloc: EvaluationAllocator) -> dict:
    """Every field of the allocator's record (its statistics included), copied; scratch
    arrays, whose contents carry nothing between picks, and a compiled pick's memo
    (``memo_*``, which the Python path neither reads nor keeps) left out."""
    state: dict = {}

    def walk(record: tuple, prefix: str) -> None:
        for field, value in zip(record._fields, record, strict=True):  # type: ignore[attr-defined]
            if hasattr(value, "_fields"):
                walk(value, f"{prefix}{field}.")
            elif field not in SCRATCH and not field.startswith("memo_"):
                state[prefix + field] = np.copy(value)

    walk(alloc.compiled_record(), "")
    return state


SCRATCH = ("n", "mu", "capped")


def run_both(domain_name: str, name: str, k: int, e: int, seed: int):
    """One generation through each loop from identical starting points."""
    domain = get_domain(domain_name)
    results = []
    for runner in (GenerationRunner(domain), None):
        rng = np.random.default_rng(seed)
        nets = policies(domain_name, rng, k)
        alloc = allocator(name, domain_name)
        alloc.start(k, e)
        starts = domain.draw_starts(rng, e)
        if runner is None:
            out = run_inline(domain, nets, alloc, starts, rng)
        else:
            assert runner.supports(nets, alloc, e)
            out = runner(nets, alloc, starts, rng)
        results.append((out, allocator_state(alloc), rng.bit_generator.state, alloc))
    return results


@pytest.mark.parametrize("domain_name", ["mountain-car", "scheduling"])
@pytest.mark.parametrize("name", sorted(ALLOCATORS))
def test_one_generation_is_identical_to_the_python_loop(domain_name: str, name: str) -> None:
    e = 300 if domain_name == "scheduling" else 1500
    for seed in range(3):
        (compiled, state_c, rng_c, alloc_c), (python, state_p, rng_p, alloc_p) = run_both(
            domain_name, name, k=12, e=e, seed=seed
        )
        np.testing.assert_array_equal(compiled[0], python[0])  # returns
        np.testing.assert_array_equal(compiled[1], python[1])  # choices
        assert compiled[0].dtype == python[0].dtype and compiled[1].dtype == python[1].dtype
        assert state_c.keys() == state_p.keys()
        for key in state_p:
            np.testing.assert_array_equal(state_c[key], state_p[key], err_msg=key)
        assert rng_c == rng_p  # the random stream was consumed identically
        for field in ("mean", "count", "std", "sem"):
            np.testing.assert_array_equal(
                getattr(alloc_c.estimates(), field), getattr(alloc_p.estimates(), field)
            )


@pytest.mark.parametrize("domain_name", ["mountain-car", "scheduling"])
@pytest.mark.parametrize(
    "name",
    [
        "uniform",
        "egreedy",
        "softmax",
        "ie-own",
        "ie-pooled",
        "moss",
        "kg",
        "thompson",
        "moderated-ie",
    ],
)
def test_neat_runs_are_identical_with_and_without_the_compiled_loop(
    domain_name: str, name: str
) -> None:
    domain = get_domain(domain_name)
    records = []
    for compiled in (True, False):
        neat = make_searcher("neat", domain, population=15, rng=np.random.default_rng(4))
        record = run_online(
            neat,
            allocator(name, domain_name),
            domain,
            generations=4,
            episodes_per_generation=150,
            seed=9,
            champion_episodes=20,
            compiled=compiled,
        )
        records.append(record)
    fast, slow = records
    np.testing.assert_array_equal(fast.returns, slow.returns)
    np.testing.assert_array_equal(fast.choices, slow.choices)
    np.testing.assert_array_equal(fast.champion_returns, slow.champion_returns)
    assert [g.best_index for g in fast.generations] == [g.best_index for g in slow.generations]
    assert [g.info for g in fast.generations] == [g.info for g in slow.generations]


def test_a_continued_generation_picks_up_the_allocator_state() -> None:
    """Half a generation in Python, the rest compiled: the same as all in Python."""
    domain = get_domain("scheduling")
    outcomes = []
    for split in (True, False):
        rng = np.random.default_rng(5)
        nets = policies("scheduling", rng, 8)
        alloc = allocator("ie-own", "scheduling")
        alloc.start(8, 200)
        starts = domain.draw_starts(rng, 200)
        first = run_inline(domain, nets, alloc, starts[:70], rng)
        runner = GenerationRunner(domain) if split else None
        if runner is None:
            rest = run_inline(domain, nets, alloc, starts[70:], rng)
        else:
            rest = runner(nets, alloc, starts[70:], rng)
        outcomes.append((np.concatenate([first[0], rest[0]]), allocator_state(alloc)))
    np.testing.assert_array_equal(outcomes[0][0], outcomes[1][0])
    for key in outcomes[1][1]:
        np.testing.assert_array_equal(outcomes[0][1][key], outcomes[1][1][key])


def test_what_it_does_not_know_runs_in_python() -> None:
    domain = get_domain("mountain-car")
    runner = GenerationRunner(domain)
    nets = policies("mountain-car", np.random.default_rng(0), 4)

    class MyUniform(Uniform):
        def _choose(self, rng: np.random.Generator) -> int:
            return super()._choose(rng)

    class Named(Uniform):
        name = "named"

    alloc = MyUniform()
    alloc.start(4, 40)
    assert not runner.supports(nets, alloc, 40)  # a subclass that may change the rule
    named = Named()
    named.start(4, 40)
    assert runner.supports(nets, named, 40)  # one that does not
    plain = Uniform()
    plain.start(4, 40)
    assert runner.supports(nets, plain, 40)
    assert not runner.supports(nets, plain, 41)  # more than the budget: Python says so
    assert not runner.supports([*nets[:3], lambda obs: 0], plain, 40)
    kalman = make_allocator("kalman")
    kalman.start(4, 40)
    assert not runner.supports(nets, kalman, 40)  # no compiled rule
    assert not GenerationRunner(GymDomain("CartPole-v1")).supports(nets, plain, 40)
    # ... and still gives the reference's results and errors.
    starts = domain.draw_starts(np.random.default_rng(1), 40)
    _, choices = runner(nets, alloc, starts, np.random.default_rng(2))
    np.testing.assert_array_equal(choices, np.arange(40) % 4)
    with pytest.raises(ValueError, match=r"select\(\) before start\(\)"):
        runner(nets, Uniform(), starts, np.random.default_rng(2))


def test_run_online_checks_the_compiled_flag() -> None:
    domain = get_domain("mountain-car")
    neat = make_searcher("neat", domain, population=5, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="compiled must be"):
        run_online(neat, make_allocator("uniform"), domain, 1, 10, seed=0, compiled=1)


@pytest.mark.parametrize("domain_name", ["mountain-car", "scheduling"])
def test_replays_give_back_the_recorded_returns_and_choices(domain_name: str) -> None:
    """replay_episodes and replay_allocation (used by benchmarks/protocol_speed.py) split a
    generation into its episodes and its allocator, each giving the loop's record."""
    domain = get_domain(domain_name)
    for name in ("uniform", "softmax", "ie-own", "thompson"):
        rng = np.random.default_rng(6)
        nets = policies(domain_name, rng, 10)
        alloc = allocator(name, domain_name)
        alloc.start(10, 400)
        starts = domain.draw_starts(rng, 400)
        before = np.random.default_rng()
        before.bit_generator.state = rng.bit_generator.state
        returns, choices = GenerationRunner(domain)(nets, alloc, starts, rng)
        for lanes in (False, True):
            replayed = replay_episodes(domain, nets, starts, choices, two_at_a_time=lanes)
            np.testing.assert_array_equal(replayed, returns)
        fresh = allocator(name, domain_name)
        fresh.start(10, 400)
        np.testing.assert_array_equal(replay_allocation(fresh, returns, before), choices)
        assert before.bit_generator.state == rng.bit_generator.state
        np.testing.assert_array_equal(fresh.estimates().mean, alloc.estimates().mean)
    with pytest.raises(ValueError, match="one candidate index"):
        replay_episodes(domain, nets, starts, choices[:-1])
    with pytest.raises(ValueError, match="replay_allocation runs a started"):
        replay_allocation(make_allocator("kalman"), returns, rng)


def test_run_online_takes_the_compiled_path_only_for_one_episode_in_flight(monkeypatch) -> None:
    calls: list[int] = []
    original = GenerationRunner.__call__

    def counting(self, policies, allocator, starts, rng, where="the generation"):
        calls.append(len(starts))
        return original(self, policies, allocator, starts, rng, where)

    monkeypatch.setattr(GenerationRunner, "__call__", counting)
    domain = get_domain("mountain-car")
    for workers, expected in ((1, [30, 30]), (2, [])):
        calls.clear()
        neat = make_searcher("neat", domain, population=5, rng=np.random.default_rng(0))
        run_online(neat, make_allocator("ie"), domain, 2, 30, seed=0, champion_episodes=0,
                   episode_workers=workers)  # fmt: skip
        assert calls == expected
