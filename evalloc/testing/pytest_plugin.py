"""evalloc's pytest plugin: fixtures and a marker for tests of allocators and searchers.

Installed with evalloc (the ``pytest11`` entry point ``evalloc`` in pyproject.toml), so
pytest loads it in any project where evalloc is installed; ``-p no:evalloc`` turns it
off. It gives:

- the marker ``@pytest.mark.evalloc_seeds(0, 1, 2)``: the test runs once per seed,
  each with the ``evalloc_seed`` fixture set to it (without the marker: seed 0);
- ``evalloc_seed``: that seed; ``evalloc_rng``: ``numpy.random.default_rng(seed)``;
- ``bandit_population``: a function ``(family="gaussian", n_arms=20, budget=2000)``
  drawing a population of :mod:`evalloc.bandits` from the seed;
- ``allocator_check`` and ``searcher_check``: :func:`evalloc.testing.check_allocator`
  and :func:`evalloc.testing.check_searcher`, for tests that take their tools as
  fixtures.

Example::

    @pytest.mark.evalloc_seeds(*range(5))
    def test_my_rule_spends_its_budget(bandit_population, evalloc_rng):
        result = simulate(MyRule(), bandit_population("bimodal"), evalloc_rng)
        assert result.pulls.sum() == 2000
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

MARKER = "evalloc_seeds"


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker, so that ``--strict-markers`` accepts it."""
    config.addinivalue_line(
        "markers",
        f"{MARKER}(*seeds): run the test once per seed, with the evalloc_seed fixture set to it",
    )


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Parametrize ``evalloc_seed`` over the seeds of the marker."""
    marker = metafunc.definition.get_closest_marker(MARKER)
    if "evalloc_seed" not in metafunc.fixturenames or marker is None:
        return
    seeds = [int(s) for s in marker.args]
    if not seeds:
        raise ValueError(f"@pytest.mark.{MARKER} needs at least one seed, e.g. ({MARKER}(0, 1))")
    metafunc.parametrize("evalloc_seed", seeds, ids=[f"seed{s}" for s in seeds])


@pytest.fixture
def evalloc_seed() -> int:
    """The test's seed: each of ``@pytest.mark.evalloc_seeds`` in turn, else 0."""
    return 0


@pytest.fixture
def evalloc_rng(evalloc_seed: int) -> Any:
    """``numpy.random.default_rng(evalloc_seed)``: a fresh generator for every test."""
    import numpy as np

    return np.random.default_rng(evalloc_seed)


@pytest.fixture
def bandit_population(evalloc_seed: int) -> Callable[..., Any]:
    """``bandit_population(family="gaussian", n_arms=20, budget=2000)``: a population of
    :data:`evalloc.bandits.FAMILIES` drawn from ``default_rng([evalloc_seed, 0])``."""
    import numpy as np

    from evalloc.bandits import FAMILIES

    def draw(family: str = "gaussian", n_arms: int = 20, budget: int = 2000) -> Any:
        if family not in FAMILIES:
            raise ValueError(f"family must be one of {', '.join(FAMILIES)}; got {family!r}")
        return FAMILIES[family](np.random.default_rng([evalloc_seed, 0]), n_arms, budget)

    return draw


@pytest.fixture
def allocator_check() -> Callable[..., None]:
    """:func:`evalloc.testing.check_allocator`."""
    from evalloc.testing import check_allocator

    return check_allocator


@pytest.fixture
def searcher_check() -> Callable[..., None]:
    """:func:`evalloc.testing.check_searcher`."""
    from evalloc.testing import check_searcher

    return check_searcher
