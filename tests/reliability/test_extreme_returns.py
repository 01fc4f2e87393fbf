"""Every allocator in the registry picks a valid candidate for any finite returns.

Returns over the whole finite range of float64, subnormals and the largest finite
floats included (and mixed within one generation), with and without a prior of such
magnitudes, one pick at a time and in batches: ``select`` must always return an index
in range, and no call may raise.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evalloc.allocators import ALLOCATORS, Prior, make_allocator

PARAMS = {"softmax": {"tau": 1.0}}


#: The largest finite float and the smallest subnormal.
BIG = 1.7976931348623157e308
TINY = 5e-324
LOW, HIGH = -323, 308  # 1e-323 is subnormal; 9.99e308 overflows and is clamped


def magnitudes(low: int = LOW, high: int = HIGH):
    """Finite floats ``± m 10^k`` with k in [low, high] (and 0), at most the
    largest finite float in magnitude."""
    exponent = st.integers(low, high)
    mantissa = st.floats(1.0, 9.99)
    sign = st.sampled_from([-1.0, 1.0])
    return st.one_of(
        st.just(0.0),
        st.builds(lambda s, m, k: s * min(m * 10.0**k, BIG), sign, mantissa, exponent),
    )


@st.composite
def generations(draw):
    k = draw(st.integers(1, 6))
    budget = draw(st.integers(k, 4 * k))
    scale = draw(st.integers(LOW, HIGH))  # one scale per generation ...
    spread = draw(st.integers(0, 6))  # ... or returns that differ by many decades
    returns = draw(
        st.lists(
            magnitudes(max(LOW, scale - spread), min(HIGH, scale + spread)),
            min_size=budget,
            max_size=budget,
        )
    )
    prior = None
    if draw(st.booleans()):
        means = draw(st.lists(magnitudes(), min_size=k, max_size=k))
        stds = draw(st.lists(magnitudes(), min_size=k, max_size=k))
        prior = Prior(mean=np.array(means), std=np.abs(np.array(stds)))
    batch = draw(st.integers(1, 3))
    return k, budget, returns, prior, batch


@pytest.mark.parametrize("name", sorted(ALLOCATORS))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=generations(), seed=st.integers(0, 2**32 - 1))
def test_select_is_always_a_valid_index(name, case, seed):
    k, budget, returns, prior, batch = case
    alloc = make_allocator(name, **PARAMS.get(name, {}))
    rng = np.random.default_rng(seed)
    alloc.start(k, budget, prior=prior)
    t = 0
    while t < budget:
        picks = alloc.select_batch(min(batch, budget - t), rng)
        for i in picks:
            assert 0 <= i < k, (name, int(i))
            alloc.observe(int(i), returns[t])
            t += 1
    est = alloc.estimates()
    assert est.count.sum() == budget


#: Generations whose squared deviations overflow a float many times over (each cycle
#: adds a deviation near 1e308), mixed with subnormals and zero: once these made
#: ``pooled_std`` divide by an ``m2_scale`` that had underflowed to 0.
CYCLES = [
    [1e308, -1e308, TINY, 0.0],
    [1e308, -1e308],
    [-1e308, 1e308],
    [BIG, -BIG],
    [BIG, BIG, BIG, -BIG],
    [TINY, -TINY, 0.0],
    [BIG, TINY, -TINY, -BIG, 0.0, 1.0],
    [-0.0, TINY, 2.2250738585072014e-308, -BIG],
]


def run_generation(name, k, returns, batch=1, seed=0):
    """One generation of ``len(returns)`` episodes answered from ``returns`` in order."""
    alloc = make_allocator(name, **PARAMS.get(name, {}))
    rng = np.random.default_rng(seed)
    alloc.start(k, len(returns))
    t = 0
    picks = []
    while t < len(returns):
        for i in alloc.select_batch(min(batch, len(returns) - t), rng):
            assert 0 <= i < k, (name, int(i))
            picks.append(int(i))
            alloc.observe(int(i), returns[t])
            t += 1
    return alloc, picks


@pytest.mark.parametrize("name", sorted(ALLOCATORS))
@pytest.mark.parametrize("cycle", CYCLES, ids=lambda c: ",".join(f"{x:g}" for x in c))
@pytest.mark.parametrize("k", [1, 2, 3, 7])
def test_cycling_extreme_returns_never_raise(name, cycle, k):
    returns = [cycle[t % len(cycle)] for t in range(max(4 * k, 40))]
    alloc, _ = run_generation(name, k, returns, batch=1 + k % 3)
    stats = alloc.stats
    assert stats.m2_scale > 0.0
    assert not math.isnan(stats.shared_std())
    assert np.all(np.isfinite(stats.m2)), stats.m2
    alloc.estimates()


#: Every finite float64: hypothesis draws subnormals, zeros of both signs and the
#: largest floats near as often as ordinary ones.
ANY_FINITE = st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=True)


@pytest.mark.parametrize("name", sorted(ALLOCATORS))
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    k=st.integers(1, 5),
    returns=st.lists(ANY_FINITE, min_size=5, max_size=30),
    batch=st.integers(1, 3),
    seed=st.integers(0, 2**32 - 1),
)
def test_any_finite_returns_never_raise(name, k, returns, batch, seed):
    returns = returns * (1 + (k * 4) // len(returns))  # enough for the warm-up
    alloc, _ = run_generation(name, k, returns, batch=batch, seed=seed)
    assert alloc.stats.m2_scale > 0.0
    assert alloc.estimates().count.sum() == len(returns)


def test_interval_estimations_own_deviation_is_in_the_returns_units_at_any_scale():
    # Returns near 1e200: the squared deviations overflow, RunningStats rescales m2,
    # and interval estimation's own deviation must undo that scale (as the pooled one does).
    for scale in (1.0, 1e200):
        ie = make_allocator("ie")
        ie.start(2, 6)
        for i, x in [(0, 1.0), (1, 2.0), (0, 3.0), (1, 2.5)]:
            ie.record(i, x * scale)
        bounds = ie.upper_bounds()
        np.testing.assert_allclose(
            bounds / scale,
            [2.0 + ie.z * np.sqrt(2.0) / np.sqrt(2), 2.25 + ie.z * np.sqrt(0.125) / np.sqrt(2)],
            rtol=1e-12,
        )
