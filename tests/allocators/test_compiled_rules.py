"""Every compiled rule against its allocator's Python ``select``/``observe``, over random
states: the same choices, the same record afterwards, the same random stream.

A state is reached in Python (a prior or none, episodes given through ``record()``,
select/observe pairs with random returns), copied, and continued once through the
Python methods and once through the compiled pair
(:func:`evalloc.runtime.compiled.replay_allocation`) with the same returns.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evalloc.allocators import ALLOCATORS, make_allocator
from evalloc.allocators.base import EvaluationAllocator
from evalloc.allocators.compiled_rule import REGISTERED
from evalloc.core.records import Prior
from evalloc.runtime.compiled import replay_allocation

PARAMS = {"softmax": {"tau": 3.0}}
COMPILED = sorted(n for n, cls in ALLOCATORS.items() if cls.state_type is not None)


def _fields(record: tuple, prefix: str = "") -> dict:
    out: dict = {}
    for field, value in zip(record._fields, record, strict=True):  # type: ignore[attr-defined]
        if hasattr(value, "_fields"):
            out.update(_fields(value, f"{prefix}{field}."))
        elif field not in ("mu", "capped") and not field.startswith("memo_"):
            # (scratch, written before it is read; and a compiled pick's memo, which the
            # Python path neither reads nor keeps: the choices check it). The state kept
            # between picks (MOSS's and Ada-UCB's bonuses, the sorted counts) is compared.
            out[prefix + field] = np.copy(value)
    return out


def test_every_registered_allocator_declares_a_registered_record() -> None:
    assert COMPILED, "no allocator has a compiled rule"
    for name in COMPILED:
        assert ALLOCATORS[name].state_type in REGISTERED, name
    assert "kalman" not in COMPILED  # stays in Python: see docs/design.md


@st.composite
def scenarios(draw: st.DrawFn) -> dict:
    k = draw(st.integers(1, 7))
    budget = draw(st.integers(k, 4 * k + 30))
    scale = draw(st.sampled_from([1.0, 100.0, 1e-3]))
    returns = st.one_of(
        st.integers(-3, 3).map(float),  # ties
        st.floats(-5.0, 5.0, allow_nan=False),
    ).map(lambda x: x * scale)
    prior = None
    if draw(st.booleans()):
        mean = draw(st.lists(st.floats(-3, 3), min_size=k, max_size=k))
        std = draw(st.lists(st.floats(0.05, 5.0), min_size=k, max_size=k))
        known = draw(st.lists(st.booleans(), min_size=k, max_size=k))
        prior = Prior(mean=np.array(mean) * scale, std=np.array(std) * scale, known=np.array(known))
    recorded = draw(st.lists(st.tuples(st.integers(0, k - 1), returns), max_size=min(budget, 3)))
    before = draw(st.integers(0, budget - len(recorded)))
    after = budget - len(recorded) - before
    n_returns = before + after
    return {
        "k": k,
        "budget": budget,
        "prior": prior,
        "recorded": recorded,
        "before": before,
        "returns": draw(st.lists(returns, min_size=n_returns, max_size=n_returns)),
        "seed": draw(st.integers(0, 2**32 - 1)),
    }


def _started(name: str, scenario: dict, rng: np.random.Generator) -> EvaluationAllocator:
    alloc = make_allocator(name, **PARAMS.get(name, {}))
    alloc.start(scenario["k"], scenario["budget"], prior=scenario["prior"])
    for i, x in scenario["recorded"]:
        alloc.record(i, x)
    for x in scenario["returns"][: scenario["before"]]:
        alloc.observe(alloc.select(rng), x)
    return alloc


@pytest.mark.parametrize("name", COMPILED)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario=scenarios())
def test_the_compiled_pair_is_select_and_observe(name: str, scenario: dict) -> None:
    rng = np.random.default_rng(scenario["seed"])
    python = _started(name, scenario, rng)
    compiled = copy.deepcopy(python)
    rng_c = copy.deepcopy(rng)
    rest = np.array(scenario["returns"][scenario["before"] :], dtype=np.float64)
    picks = []
    for x in rest:
        i = python.select(rng)
        python.observe(i, float(x))
        picks.append(i)
    choices = replay_allocation(compiled, rest, rng_c)
    np.testing.assert_array_equal(choices, np.array(picks, dtype=np.int32))
    assert rng.bit_generator.state == rng_c.bit_generator.state
    mine, theirs = _fields(python.compiled_record()), _fields(compiled.compiled_record())
    assert mine.keys() == theirs.keys()
    for key in mine:
        np.testing.assert_array_equal(mine[key], theirs[key], err_msg=key)


@pytest.mark.parametrize("name", COMPILED)
def test_a_generation_may_pass_between_the_paths_at_any_episode(name: str) -> None:
    """Chunks of a generation alternating between the compiled pair and select/observe
    (a compiled rule's memo, such as interval estimation's, must notice the episodes the
    Python path took): the same choices and random stream as Python alone."""
    returns = np.round(np.random.default_rng(2).normal(size=300), 1)  # with ties
    outcomes = []
    for mixed in (True, False):
        rng = np.random.default_rng(3)
        alloc = make_allocator(name, **PARAMS.get(name, {}))
        alloc.start(9, 300)
        choices = np.empty(300, dtype=np.int32)
        for chunk, first in enumerate(range(0, 300, 37)):
            last = min(first + 37, 300)
            if mixed and chunk % 2 == 0:
                choices[first:last] = replay_allocation(alloc, returns[first:last], rng)
                continue
            for j in range(first, last):
                choices[j] = i = alloc.select(rng)
                alloc.observe(i, float(returns[j]))
        outcomes.append((choices, rng.bit_generator.state))
    np.testing.assert_array_equal(outcomes[0][0], outcomes[1][0])
    assert outcomes[0][1] == outcomes[1][1]


@pytest.mark.parametrize("name", COMPILED)
def test_returns_beyond_the_compiled_range_continue_in_python(name: str) -> None:
    """Returns beyond 1e50 (where the Python rules standardize) take the Python path for
    the rest of the generation, on the same state: the same choices."""
    returns = np.random.default_rng(0).normal(size=60) * 1e60
    outcomes = []
    for compiled in (True, False):
        rng = np.random.default_rng(1)
        alloc = make_allocator(name, **PARAMS.get(name, {}))
        alloc.start(5, 60)
        if compiled:
            choices = replay_allocation(alloc, returns, rng)
        else:
            choices = np.empty(60, dtype=np.int32)
            for j, x in enumerate(returns):
                choices[j] = i = alloc.select(rng)
                alloc.observe(i, float(x))
        outcomes.append((choices, alloc.estimates().mean, rng.bit_generator.state))
    np.testing.assert_array_equal(outcomes[0][0], outcomes[1][0])
    np.testing.assert_array_equal(outcomes[0][1], outcomes[1][1])
    assert outcomes[0][2] == outcomes[1][2]


@pytest.mark.parametrize("name", [n for n in COMPILED if ALLOCATORS[n].warms_up])
def test_the_compiled_warm_up_passes_over_recorded_candidates(name: str) -> None:
    alloc = make_allocator(name, **PARAMS.get(name, {}))
    alloc.start(4, 20)
    alloc.record(1, 0.5)
    alloc.record(2, 0.25)
    choices = replay_allocation(alloc, np.zeros(2), np.random.default_rng(0))
    np.testing.assert_array_equal(choices, [0, 3])
