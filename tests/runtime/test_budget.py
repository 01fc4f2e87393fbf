"""The run's budget: the fixed one keeps every number, the adaptive one spends exactly its
total in generations its rule ends, on the compiled path, the Python path and with
episode workers alike; and a compiled generation spent in chunks is the same as one call."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from evalloc.allocators import make_allocator
from evalloc.domains import get_domain
from evalloc.runtime import run_inline, run_online
from evalloc.runtime.budget import AdaptiveBudget, FixedBudget, make_budget
from evalloc.runtime.compiled import GenerationRunner
from evalloc.searchers import SEARCHERS, make_searcher

sys.path.insert(0, str(Path(__file__).parent))
from test_compiled import allocator, allocator_state, policies


def adaptive_run(searcher: str, domain_name: str, allocator_name: str = "ie", **kwargs):
    domain = get_domain(domain_name)
    found = make_searcher(searcher, domain, population=10, rng=np.random.default_rng(3))
    options = {"total_episodes": 1_003, "episodes_per_generation": 120, **kwargs}
    return run_online(
        found,
        make_allocator(allocator_name),
        domain,
        generations=None,
        seed=11,
        champion_episodes=5,
        budget="adaptive",
        **options,
    )


@pytest.mark.parametrize("searcher", sorted(SEARCHERS))
@pytest.mark.parametrize("domain_name", ["mountain-car", "scheduling"])
def test_an_adaptive_run_spends_its_total_exactly_with_every_searcher(searcher, domain_name):
    record = adaptive_run(searcher, domain_name)
    episodes = record.generation_episodes
    assert record.returns.shape == (1_003,) and record.choices.shape == (1_003,)
    assert episodes.sum() == 1_003
    assert (episodes[:-1] >= 10).all()  # every generation got at least its warm-up
    assert (episodes[:-1] <= 120).all()  # and at most its cap
    assert episodes[-1] <= 120 + 10  # the last one may keep a tail shorter than a warm-up
    offsets = record.generation_offsets
    for g, summary in enumerate(record.generations):
        part = record.returns[offsets[g] : offsets[g + 1]]
        assert summary.mean_return == pytest.approx(part.mean())
        assert np.bincount(record.choices[offsets[g] : offsets[g + 1]], minlength=10).tolist() == (
            summary.counts.tolist()
        )


@pytest.mark.parametrize("domain_name", ["mountain-car", "scheduling"])
@pytest.mark.parametrize("allocator_name", ["uniform", "egreedy", "ie", "thompson"])
def test_an_adaptive_run_is_the_same_compiled_and_in_python(domain_name, allocator_name):
    fast = adaptive_run("neat", domain_name, allocator_name, compiled=True)
    slow = adaptive_run("neat", domain_name, allocator_name, compiled=False)
    np.testing.assert_array_equal(fast.returns, slow.returns)
    np.testing.assert_array_equal(fast.choices, slow.choices)
    np.testing.assert_array_equal(fast.generation_episodes, slow.generation_episodes)
    np.testing.assert_array_equal(fast.champion_returns, slow.champion_returns)


def test_an_adaptive_run_with_episode_workers_gives_the_same_numbers_on_every_pool():
    from evalloc.runtime import WorkerPool

    domain = get_domain("scheduling")
    inline = adaptive_run("cma", "scheduling", episode_workers=3)
    with WorkerPool(domain, 3, "threads") as pool:
        threads = adaptive_run("cma", "scheduling", episode_workers=3, pool=pool)
    np.testing.assert_array_equal(inline.returns, threads.returns)
    np.testing.assert_array_equal(inline.generation_episodes, threads.generation_episodes)


def test_the_fixed_budget_is_the_paper_loop_whichever_way_it_is_given():
    domain = get_domain("mountain-car")
    records = []
    for sizes in ({"generations": 3}, {"generations": None, "total_episodes": 180}):
        neat = make_searcher("neat", domain, population=10, rng=np.random.default_rng(2))
        records.append(
            run_online(
                neat,
                make_allocator("ie"),
                domain,
                episodes_per_generation=60,
                seed=4,
                champion_episodes=5,
                **sizes,
            )
        )
    np.testing.assert_array_equal(records[0].returns, records[1].returns)
    assert records[0].generation_episodes.tolist() == [60, 60, 60]
    assert records[0].generation_offsets.tolist() == [0, 60, 120, 180]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"total_episodes": 9}, "total_episodes (9) of at least one generation's warm-up"),
        ({"episodes_per_generation": 9}, "cap (9) of at least one generation's warm-up"),
        ({"total_episodes": None}, "needs total_episodes"),
        ({"generations": 4}, "not generations"),
    ],
)
def test_bad_adaptive_budgets_are_refused_before_any_episode(kwargs, message, monkeypatch):
    domain = get_domain("mountain-car")  # the registry's one instance: patched, then restored
    calls = []
    domain_episode = domain.episode

    def counted(policy, start):
        calls.append(1)
        return domain_episode(policy, start)

    monkeypatch.setattr(domain, "episode", counted)
    neat = make_searcher("neat", domain, population=10, rng=np.random.default_rng(3))
    options = {"generations": None, "total_episodes": 100, "episodes_per_generation": 50}
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        run_online(
            neat, make_allocator("ie"), domain, seed=1, budget="adaptive", **(options | kwargs)
        )
    assert not calls


def test_the_last_generation_keeps_a_tail_shorter_than_a_warm_up():
    budget = AdaptiveBudget(total_episodes=205, cap=100)
    assert budget.start_generation(10) == 100
    budget.spend(100)
    # 105 remain: a generation of 100 would leave 5, less than a warm-up of 10.
    assert budget.start_generation(10) == 105
    assert FixedBudget(2, 7).start_generation(3) == 7
    with pytest.raises(ValueError, match="budget must be one of"):
        make_budget("sometimes", generations=1, episodes_per_generation=1, total_episodes=1)


def test_the_rule_is_invariant_to_affine_changes_of_the_returns():
    """The same returns, scaled and shifted: the same decision after every chunk."""
    rng = np.random.default_rng(0)
    true = rng.normal(size=12)
    decisions = []
    for a, b in ((1.0, 0.0), (250.0, -7_000.0), (0.01, 3.0)):
        budget = AdaptiveBudget(total_episodes=10_000, cap=600)
        alloc = make_allocator("ie")
        draws = np.random.default_rng(1)
        made = []
        for _ in range(3):  # three generations, so the noise and drift carry over
            alloc.start(12, budget.start_generation(12))
            while (n := budget.next_chunk(alloc)) > 0:
                for _ in range(n):
                    i = alloc.select(draws)
                    alloc.observe(i, a * (true[i] + draws.normal()) + b)
                budget.spend(n)
            budget.end_generation(alloc)
            made.append(int(alloc.stats.spent))
            true = true + 0.3
        decisions.append(made)
    assert decisions[0] == decisions[1] == decisions[2]


@pytest.mark.parametrize("domain_name", ["mountain-car", "scheduling"])
@pytest.mark.parametrize("name", ["uniform", "egreedy", "softmax", "ie-own", "ie-pooled"])
def test_a_compiled_generation_in_chunks_is_one_call_bit_for_bit(domain_name, name):
    """What the adaptive budget relies on: GenerationRunner called on consecutive chunks
    of one started generation gives the records, allocator state and random stream of
    one call."""
    domain = get_domain(domain_name)
    e, k = 240, 12
    outcomes = []
    for chunks in ((e,), (k, k, 36, 1, 100, e - 161)):
        rng = np.random.default_rng(8)
        nets = policies(domain_name, rng, k)
        alloc = allocator(name, domain_name)
        alloc.start(k, e)
        starts = domain.draw_starts(rng, e)
        runner = GenerationRunner(domain)
        returns, choices, first = [], [], 0
        for n in chunks:
            assert runner.supports(nets, alloc, n)
            r, c = runner(nets, alloc, starts[first : first + n], rng)
            returns.append(r)
            choices.append(c)
            first += n
        outcomes.append(
            (np.concatenate(returns), np.concatenate(choices), allocator_state(alloc), rng)
        )
    (one_r, one_c, one_state, one_rng), (many_r, many_c, many_state, many_rng) = outcomes
    np.testing.assert_array_equal(one_r, many_r)
    np.testing.assert_array_equal(one_c, many_c)
    for key in one_state:
        np.testing.assert_array_equal(one_state[key], many_state[key], err_msg=key)
    assert one_rng.bit_generator.state == many_rng.bit_generator.state
    # and the same as the readable reference
    rng = np.random.default_rng(8)
    nets = policies(domain_name, rng, k)
    alloc = allocator(name, domain_name)
    alloc.start(k, e)
    reference = run_inline(domain, nets, alloc, domain.draw_starts(rng, e), rng)
    np.testing.assert_array_equal(reference[0], one_r)
