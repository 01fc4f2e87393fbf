"""Hypothesis strategies for property tests of allocators (needs the ``testing`` extra).

A *reward table* is what a bandit population holds (:class:`evalloc.bandits.Population`):
``rewards[i, j]``, the return of the j-th pull of arm i. Property tests draw tables
and budgets from these strategies and check what must hold for every one of them::

    from hypothesis import given
    from evalloc.testing.strategies import reward_tables

    @given(reward_tables())
    def test_every_pick_is_valid(table):
        ...
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from evalloc.bandits import Population


@st.composite
def reward_tables(
    draw: Any,
    n_arms: st.SearchStrategy[int] | None = None,
    pulls: st.SearchStrategy[int] | None = None,
    magnitude: float = 1e300,
) -> np.ndarray:
    """(K, e) float64 tables of finite returns.

    Args:
        n_arms: strategy for K (default 1 .. 8).
        pulls: strategy for e, the pulls per arm (default 1 .. 30).
        magnitude: the largest absolute return; every finite float up to it may be
            drawn, tiny and subnormal ones included, and so may repeated values.
    """
    k = draw(n_arms if n_arms is not None else st.integers(1, 8))
    e = draw(pulls if pulls is not None else st.integers(1, 30))
    values = st.floats(-magnitude, magnitude, allow_nan=False, allow_infinity=False)
    return draw(hnp.arrays(np.float64, (k, e), elements=values))


@st.composite
def populations(draw: Any, **table_options: Any) -> Population:
    """:class:`~evalloc.bandits.Population` s whose arm means and stds are those of their
    own tables (so "the best arm" is the best on the drawn returns)."""
    table = draw(reward_tables(**table_options))
    with np.errstate(over="ignore", invalid="ignore"):
        means = np.mean(table / 2.0, axis=1) * 2.0  # halved first: the sum stays finite
        stds = np.std(table / 2.0, axis=1) * 2.0
    return Population("hypothesis", means, np.nan_to_num(stds, posinf=np.finfo(float).max), table)


@st.composite
def tables_with_budgets(draw: Any, **table_options: Any) -> tuple[np.ndarray, int]:
    """A reward table and a budget from K (every warm-up fits) to K times e; drive an
    allocator through it with :func:`evalloc.testing.run_table`, which wraps an arm's
    pulls around its row when the allocator pulls it more than e times."""
    table = draw(reward_tables(**table_options))
    k, e = table.shape
    return table, draw(st.integers(k, k * e))
