"""A prior whose means differ by a subnormal amount: the index rules standardize by
the spread of the means, and one over a subnormal spread overflows. Found by
tests/reliability/test_extreme_returns.py on some hypothesis draws."""

import numpy as np
import pytest

from evalloc.allocators import ALLOCATORS, make_allocator
from evalloc.core.records import Prior

PRIORS = {
    "a subnormal mean beside zeros, one huge std": Prior(
        mean=[0, 0, 0, -1e-308, 0], std=[0, 0, 0, 0, 1e51]
    ),
    "subnormal means and stds": Prior(
        mean=[5e-324, 0, -5e-324, 1e-310, 0], std=[1e-320, 0, 1e300, 0, 5e-324]
    ),
}
RETURNS = [0.0, 5e-324, 0.0, -5e-324, 1e-310, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("prior", PRIORS.values(), ids=PRIORS.keys())
@pytest.mark.parametrize("name", sorted(ALLOCATORS))
def test_every_allocator_picks_a_valid_candidate_under_a_subnormal_prior(name, prior):
    allocator = make_allocator(name, **({"tau": 50.0} if name == "softmax" else {}))
    rng = np.random.default_rng(0)
    allocator.start(5, len(RETURNS), prior=prior)
    for r in RETURNS:
        i = allocator.select(rng)
        assert 0 <= i < 5
        allocator.observe(i, r)
    assert allocator.estimates().count.sum() == len(RETURNS)
