"""Fixtures of the experiment tests."""

import pytest
from experiment_helpers import small_grid

from evalloc.experiments.grid import Grid


@pytest.fixture(scope="session")
def grid() -> Grid:
    """The small grid every backend runs."""
    return small_grid()
