"""Interval estimation with moderated deviations (evalloc/allocators/moderated.py)."""

import math

import numpy as np
import pytest
from scipy import special

from evalloc.allocators import IntervalEstimation, ModeratedIntervalEstimation
from evalloc.allocators.moderated import (
    MIN_FIT,
    _fit_prior,
    _inverse_trigamma,
    _tetragamma,
    _trigamma,
    fit_variance_prior,
)
from evalloc.bandits import Population, bimodal, simulate


def _fill(alloc, stds, pulls, seed):
    """Give candidate i ``pulls[i]`` returns of noise ``stds[i]`` through record()."""
    rng = np.random.default_rng(seed)
    alloc.start(len(stds), int(sum(pulls)) + 50)
    for i, (sd, n) in enumerate(zip(stds, pulls, strict=True)):
        for _ in range(n):
            alloc.record(i, float(-100.0 + i + sd * rng.standard_normal()))
    return alloc


def test_polygamma_kernels_match_scipy():
    for x in [0.01, 0.5, 1.0, 2.5, 5.9, 6.0, 17.0, 1e3]:
        assert _trigamma(x) == pytest.approx(float(special.polygamma(1, x)), rel=1e-8)
        assert _tetragamma(x) == pytest.approx(float(special.polygamma(2, x)), rel=1e-7)
    for y in [1e-5, 0.01, 0.3, 1.0, 4.9, 100.0, 1e6]:
        assert _trigamma(_inverse_trigamma(y)) == pytest.approx(y, rel=1e-9)


@pytest.mark.parametrize(
    "stds, low, high",
    [(np.geomspace(1.0, 300.0, 400), 0.0, 5.0), (np.full(400, 50.0), 20.0, math.inf)],
    ids=["noise spread 300x: d0 small", "noise alike: d0 large"],
)
def test_kernel_fit_matches_the_scipy_reference(stds, low, high):
    alloc = _fill(ModeratedIntervalEstimation(), stds, [2, 3, 5, 9] * 100, seed=1)
    s = alloc.stats
    d0, s0 = _fit_prior(s.count, s.m2, s.m2_scale)
    ref_d0, ref_s0 = fit_variance_prior(s.count, s.m2)
    assert low < d0 <= high
    assert d0 == pytest.approx(ref_d0, rel=1e-7)
    assert s0 == pytest.approx(ref_s0, rel=1e-7)
    assert alloc.variance_prior() == pytest.approx((ref_d0, ref_s0), rel=1e-12)


def test_identical_spreads_give_an_infinite_d0_and_one_deviation_for_all():
    alloc = ModeratedIntervalEstimation()
    alloc.start(8, 100)
    for i in range(8):  # every candidate the same two returns, shifted
        alloc.record(i, -10.0 * i)
        alloc.record(i, -10.0 * i + 3.0)
    assert _fit_prior(alloc.stats.count, alloc.stats.m2, 1.0)[0] == math.inf
    d0, s0 = alloc.variance_prior()
    # Eq. 13 with d0 = inf: s0^2 = exp(mean of e_i), e_i the log variance corrected for
    # its bias at one degree of freedom, log s^2 - psi(1/2) + log(1/2).
    s_squared = 3.0**2 / 2.0
    expected = math.sqrt(s_squared * math.exp(-float(special.digamma(0.5)) + math.log(0.5)))
    assert d0 == math.inf and s0 == pytest.approx(expected)
    assert np.allclose(alloc.moderated_std(), s0)


def test_moderated_deviation_lies_between_own_and_prior():
    alloc = _fill(ModeratedIntervalEstimation(), np.geomspace(1.0, 300.0, 30), [4] * 30, seed=2)
    d0, s0 = alloc.variance_prior()
    own = alloc.estimates().std
    mod = alloc.moderated_std()
    assert np.all(mod >= np.minimum(own, s0) - 1e-9) and np.all(mod <= np.maximum(own, s0) + 1e-9)
    # Smyth 2004, Eq. 9, by hand for one candidate:
    assert mod[7] ** 2 == pytest.approx((d0 * s0**2 + 3 * own[7] ** 2) / (d0 + 3))


def test_fewer_than_min_fit_spreads_use_the_shared_deviation():
    alloc = _fill(ModeratedIntervalEstimation(), [5.0] * 6, [2] * (MIN_FIT - 1) + [1] * 4, 4)
    assert alloc.variance_prior() == (math.inf, alloc.stats.shared_std())


def test_repeated_returns_are_left_out_of_the_fit():
    alloc = _fill(ModeratedIntervalEstimation(), np.geomspace(1, 100, 20), [4] * 20, seed=5)
    before = alloc.variance_prior()
    tied = ModeratedIntervalEstimation()
    tied.start(22, 200)
    rng = np.random.default_rng(5)  # the same returns as above ...
    for i, sd in enumerate(np.geomspace(1, 100, 20)):
        for _ in range(4):
            tied.record(i, float(-100.0 + i + sd * rng.standard_normal()))
    for i in (20, 21):  # ... plus two candidates that returned exactly the same twice
        tied.record(i, -7.0)
        tied.record(i, -7.0)
    assert tied.variance_prior() == pytest.approx(before, rel=1e-12)
    d0, s0 = before
    assert tied.moderated_std()[20] == pytest.approx(math.sqrt(d0 * s0**2 / (d0 + 1)))


def test_choices_are_the_argmax_of_the_reference_bounds():
    alloc = ModeratedIntervalEstimation()
    rng, env = np.random.default_rng(0), np.random.default_rng(1)
    sd = np.geomspace(1.0, 30.0, 25)
    alloc.start(25, 2000)
    for t in range(2000):
        bounds = alloc.upper_bounds() if t >= 25 else None
        i = alloc.select(rng)
        if bounds is not None:
            assert i == int(np.argmax(bounds)), t
        alloc.observe(i, float(0.2 * i + sd[i] * env.normal()))


@pytest.mark.parametrize("a, b", [(1e-3, 0.0), (7.0, -1e4), (1e4, 3.0), (2.0**-30, 0.0)])
def test_choices_do_not_change_under_an_affine_change_of_the_returns(a, b):
    pop = bimodal(np.random.default_rng(11), n_arms=30, budget=1500)
    moved = Population(pop.family, a * pop.means + b, a * pop.stds, a * pop.rewards + b)
    base = simulate(ModeratedIntervalEstimation(), pop, np.random.default_rng(2))
    other = simulate(ModeratedIntervalEstimation(), moved, np.random.default_rng(2))
    assert np.array_equal(base.choices, other.choices)


@pytest.mark.slow
def test_less_regret_than_ie_pooled_on_bimodal_bandits_paired():
    # Seeds 3000+ are outside those the rule was designed on (0-59) and measured on
    # (1000+, benchmarks/allocator_comparison.py and benchmarks/peers.py).
    diffs = []
    for s in range(20):
        pop = bimodal(np.random.default_rng(3000 + s))
        new = simulate(ModeratedIntervalEstimation(), pop, np.random.default_rng(s)).regret
        old = simulate(IntervalEstimation(std_estimate="pooled"), pop, np.random.default_rng(s))
        diffs.append(new - old.regret)
    d = np.array(diffs)
    assert d.mean() + 3 * d.std(ddof=1) / np.sqrt(d.size) < 0, d.mean()


@pytest.mark.parametrize(
    "sd, finite", [(np.geomspace(1.0, 30.0, 25), True), (np.full(25, 4.0), False)]
)
def test_the_compiled_rule_makes_the_python_choices_where_the_fit_decides(sd, finite):
    """The compiled pair (what the compiled generation loop runs) against select/observe
    from a state reached with each candidate's own noise, in both fit branches (d0
    finite, d0 infinite), bit for bit. (tests/allocators/test_compiled_rules.py covers
    small random states, tests/runtime/test_compiled.py both domains.)"""
    import copy

    from evalloc.runtime.compiled import replay_allocation

    python = ModeratedIntervalEstimation()
    python.start(25, 3000)
    rng, env = np.random.default_rng(0), np.random.default_rng(1)
    for _ in range(1000):
        i = python.select(rng)
        noise = env.normal() if finite else (-1.0) ** python.stats.count[i]  # alike: +-1
        python.observe(i, float(0.2 * i + sd[i] * noise))
    assert math.isfinite(python.variance_prior()[0]) == finite
    compiled, rng_c = copy.deepcopy(python), copy.deepcopy(rng)
    rest = 0.2 * np.arange(2000) % 5.0 + 4.0 * env.standard_normal(2000)
    picks = []
    for x in rest:
        i = python.select(rng)
        python.observe(i, float(x))
        picks.append(i)
    np.testing.assert_array_equal(replay_allocation(compiled, rest, rng_c), picks)
    np.testing.assert_array_equal(compiled.stats.m2, python.stats.m2)
    assert compiled.variance_prior() == python.variance_prior()
