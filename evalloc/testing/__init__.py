"""A testing kit for allocators and searchers, the one evalloc's own tests use.

- :func:`check_allocator`: the allocator contract (start, select, observe,
  select_batch, estimates; pending picks; budgets; reuse across generations; bad
  input refused; returns of any finite scale; the same picks from the same
  generator; a copy or pickle continuing identically), in the spirit of
  gymnasium's ``check_env``.
- :func:`check_searcher`: the ask/tell contract (candidates unchanged until tell,
  determinism, unevaluated candidates ranked last, the champion).
- :func:`assert_allocator_beats` and :func:`compare_allocators`: paired comparisons on
  the bandit families of :mod:`evalloc.bandits` with fixed seeds, the effect size and
  p-value in the failure message.
- :func:`run_table`: one generation on a fixed table of returns;
  :mod:`evalloc.testing.strategies`: hypothesis strategies for such tables (the
  ``testing`` extra).
- :mod:`evalloc.testing.pytest_plugin`: fixtures (``evalloc_rng``,
  ``bandit_population``, ...) and the marker ``evalloc_seeds``, loaded by pytest
  wherever evalloc is installed.

A user's test file (``examples/test_my_allocator.py`` is one to copy)::

    from evalloc.testing import assert_allocator_beats, check_allocator
    from evalloc.allocators import Uniform

    def test_contract():
        check_allocator(lambda: MyRule(tau=5.0))

    def test_beats_uniform():
        assert_allocator_beats(lambda: MyRule(tau=5.0), Uniform, family="gaussian")

The checks use the public contract only; a failure raises :class:`ContractError`
(an ``AssertionError``) saying what broke and showing the calls that reproduce it.
"""

from evalloc.testing.allocator_check import ALLOCATOR_CHECKS, ContractError, check_allocator
from evalloc.testing.searcher_check import check_searcher, estimates_of
from evalloc.testing.statistical import (
    METRICS,
    Comparison,
    assert_allocator_beats,
    compare_allocators,
)
from evalloc.testing.tables import run_table

__all__ = [
    "ALLOCATOR_CHECKS",
    "METRICS",
    "Comparison",
    "ContractError",
    "assert_allocator_beats",
    "check_allocator",
    "check_searcher",
    "compare_allocators",
    "estimates_of",
    "run_table",
]
