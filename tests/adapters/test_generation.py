"""run_generation: the body of the drop-in loop around someone else's optimizer."""

from __future__ import annotations

import numpy as np
import pytest

from evalloc.adapters import run_generation
from evalloc.allocators import make_allocator


class CountingDomain:
    """Episode return = the candidate's value + the episode's start; records every call."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, float]] = []

    def draw_starts(self, rng, n):
        return rng.normal(size=n)

    def episode(self, policy, start):
        self.calls.append((policy, start))
        return policy + start, 1


def test_spends_the_budget_and_returns_the_episodes_in_order():
    domain = CountingDomain()
    policies = [0.0, 10.0, -10.0]
    starts = np.arange(30) * 0.01
    estimates, returns = run_generation(
        make_allocator("ie"), policies, domain, 30, np.random.default_rng(0), starts=starts
    )
    assert estimates.count.sum() == 30 and returns.shape == (30,)
    np.testing.assert_array_equal(returns, [p + s for p, s in domain.calls])
    np.testing.assert_array_equal([s for _, s in domain.calls], starts)
    assert estimates.count[1] > estimates.count[2]  # IE favours the best candidate
    np.testing.assert_allclose(
        estimates.mean[1], 10.0 + np.mean([s for p, s in domain.calls if p == 10.0])
    )


def test_draws_the_starts_from_rng_when_none_are_given():
    a, b = CountingDomain(), CountingDomain()
    run_generation(make_allocator("uniform"), [0.0, 1.0], a, 8, np.random.default_rng(3))
    run_generation(make_allocator("uniform"), [0.0, 1.0], b, 8, np.random.default_rng(3))
    assert a.calls == b.calls and len({s for _, s in a.calls}) == 8


def test_bad_input_is_rejected_clearly():
    alloc = make_allocator("uniform")
    with pytest.raises(ValueError, match="at least one policy"):
        run_generation(alloc, [], CountingDomain(), 5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="starts has 3 entries; one per episode"):
        run_generation(alloc, [0.0], CountingDomain(), 5, np.random.default_rng(0), np.zeros(3))
