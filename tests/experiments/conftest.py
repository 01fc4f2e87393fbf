"""Fixtures of the experiment tests."""

import pytest
from experiment_helpers import small_grid

from evalloc.experiments.grid import Grid


@pytest.fixture(scope="session")
def grid() -> Grid:
    """A small grid of NEAT runs."""
    return small_grid()


@pytest.fixture(scope="session")
def all_searchers_grid() -> Grid:
    """A small grid with every searcher (NEAT, CMA-ES, ES): the one every backend runs."""
    return small_grid(seeds=(0,), searchers=("neat", "cma", "es"))
