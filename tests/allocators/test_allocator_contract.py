"""Every registered allocator through the same loop: the contract of base.py."""

import re
import sys

import numpy as np
import pytest

from evalloc.allocators import ALLOCATORS, EvaluationAllocator, Prior, make_allocator
from evalloc.testing import check_allocator

# Parameters an allocator needs for these tests (those without defaults). A new entry
# in the registry that needs parameters must add them here.
CONTRACT_PARAMS: dict[str, dict] = {"softmax": {"tau": 50.0}}

NAMES = sorted(ALLOCATORS)


def _make(name: str) -> EvaluationAllocator:
    return make_allocator(name, **CONTRACT_PARAMS.get(name, {}))


def _episode(i: int, rng: np.random.Generator) -> float:
    return -500.0 + 10.0 * i + 50.0 * rng.normal()


def _run(alloc, n, budget, seed):
    rng = np.random.default_rng(seed)
    env = np.random.default_rng(seed + 1)
    alloc.start(n, budget)
    choices, returns = [], []
    for _ in range(budget):
        i = alloc.select(rng)
        assert isinstance(i, int) and 0 <= i < n
        x = _episode(i, env)
        alloc.observe(i, x)
        choices.append(i)
        returns.append(x)
    return np.array(choices), np.array(returns)


def test_registry_names_and_classes():
    assert {"uniform", "egreedy", "softmax", "ie"} <= set(ALLOCATORS)
    for name, cls in ALLOCATORS.items():
        assert cls.name == name
        assert issubclass(cls, EvaluationAllocator)
        assert type(_make(name)) is cls
        # One rule per module, whose docstring cites the paper it implements (a year).
        citation = re.search(r"\b(19|20)\d\d\b", sys.modules[cls.__module__].__doc__ or "")
        assert citation, f"{cls.__module__} cites no paper"


@pytest.mark.parametrize("name", NAMES)
def test_passes_the_testing_kit(name):
    """evalloc.testing.check_allocator, the kit users run on their own rules."""
    check_allocator(lambda: _make(name))


@pytest.mark.parametrize("name", NAMES)
def test_loop_spends_the_budget_exactly_and_estimates_match_numpy(name):
    alloc = _make(name)
    n, budget = 12, 300
    choices, returns = _run(alloc, n, budget, seed=3)
    s = alloc.stats
    assert s.spent == budget and s.remaining == 0 and alloc.remaining == 0
    assert s.n_pending == 0 and s.count.sum() == budget
    with pytest.raises(RuntimeError, match="budget of 300 episodes is spent"):
        alloc.select(np.random.default_rng(0))
    est = alloc.estimates()
    for i in range(n):
        xs = returns[choices == i]
        assert est.count[i] == xs.size
        if xs.size == 0:
            assert np.isnan(est.mean[i])
        else:
            assert est.mean[i] == pytest.approx(xs.mean())
        if xs.size >= 2:
            assert est.std[i] == pytest.approx(xs.std(ddof=1))
            assert est.sem[i] == pytest.approx(xs.std(ddof=1) / np.sqrt(xs.size))
        else:
            assert np.isnan(est.std[i]) and np.isnan(est.sem[i])


@pytest.mark.parametrize("name", NAMES)
def test_fixed_seed_gives_identical_choices(name):
    a, _ = _run(_make(name), 10, 400, seed=11)
    b, _ = _run(_make(name), 10, 400, seed=11)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", NAMES)
def test_start_resets_for_a_new_generation(name):
    alloc = _make(name)
    _run(alloc, 10, 200, seed=1)
    first, _ = _run(alloc, 5, 50, seed=2)
    fresh, _ = _run(_make(name), 5, 50, seed=2)
    np.testing.assert_array_equal(first, fresh)
    assert alloc.stats.count.shape == (5,)


@pytest.mark.parametrize("name", NAMES)
def test_accepts_a_prior(name):
    alloc = _make(name)
    alloc.start(4, 40, prior=Prior(mean=np.zeros(4), std=np.ones(4)))
    assert alloc.select(np.random.default_rng(0)) in range(4)
    with pytest.raises(ValueError, match="prior has 3 candidates"):
        alloc.start(4, 40, prior=Prior(mean=np.zeros(3), std=np.ones(3)))


@pytest.mark.parametrize("name", NAMES)
def test_select_batch_is_k_selects_all_pending(name):
    n, k = 10, 25
    batched, sequential = _make(name), _make(name)
    for alloc in (batched, sequential):
        alloc.start(n, 100)
    # The same 30 observed episodes for both, then k picks each.
    env_a, env_b = np.random.default_rng(5), np.random.default_rng(5)
    rng_a, rng_b = np.random.default_rng(6), np.random.default_rng(6)
    for _ in range(30):
        i, j = batched.select(rng_a), sequential.select(rng_b)
        batched.observe(i, _episode(i, env_a))
        sequential.observe(j, _episode(j, env_b))
    batch = batched.select_batch(k, rng_a)
    one_by_one = [sequential.select(rng_b) for _ in range(k)]
    assert batch.dtype == np.int64 and batch.shape == (k,)
    np.testing.assert_array_equal(batch, one_by_one)
    s = batched.stats
    assert s.n_pending == k and s.pending.sum() == k and s.remaining == 100 - 30 - k
    np.testing.assert_array_equal(s.pending, np.bincount(batch, minlength=n))
    assert s.count.sum() == 30  # nothing observed yet
    for i in batch[::-1]:  # returns arrive in any order
        batched.observe(int(i), _episode(int(i), env_a))
    assert s.n_pending == 0 and s.count.sum() == 30 + k


@pytest.mark.parametrize("name", NAMES)
def test_select_batch_too_large_raises_and_changes_nothing(name):
    alloc = _make(name)
    alloc.start(10, 20)
    alloc.select_batch(15, np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="at most 5"):
        alloc.select_batch(6, np.random.default_rng(0))
    assert alloc.stats.n_pending == 15
    assert alloc.select_batch(5, np.random.default_rng(0)).shape == (5,)


@pytest.mark.parametrize("name", NAMES)
def test_batches_spend_the_budget_exactly(name):
    alloc = _make(name)
    rng, env = np.random.default_rng(0), np.random.default_rng(1)
    alloc.start(10, 205)
    while alloc.remaining:
        batch = alloc.select_batch(min(8, alloc.remaining), rng)
        for i in batch:
            alloc.observe(int(i), _episode(int(i), env))
    assert alloc.stats.spent == 205 and alloc.stats.count.sum() == 205


@pytest.mark.parametrize("name", ["uniform", "softmax", "ie"])
def test_first_batch_of_k_covers_every_candidate_once(name):
    alloc = _make(name)
    alloc.start(10, 100)
    np.testing.assert_array_equal(alloc.select_batch(10, np.random.default_rng(0)), np.arange(10))


@pytest.mark.parametrize("name", ["softmax", "ie"])
def test_batch_beyond_the_warm_up_before_any_return_goes_round_robin(name):
    alloc = _make(name)
    alloc.start(4, 100)
    batch = alloc.select_batch(10, np.random.default_rng(0))
    np.testing.assert_array_equal(batch, np.arange(10) % 4)


def test_observe_without_a_pending_pick_is_rejected():
    alloc = _make("uniform")
    alloc.start(3, 10)
    i = alloc.select(np.random.default_rng(0))
    alloc.observe(i, 1.0)
    with pytest.raises(ValueError, match="no pending pick"):
        alloc.observe(i, 1.0)
