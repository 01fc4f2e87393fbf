"""Every compiled index rule chooses what its plain-numpy reference says, on random states.

The states are reached through the contract only (``start`` with or without a prior,
``select``/``select_batch``, ``observe`` of random returns at random scales), so the
check holds for the states the rules meet in use: counts spread unevenly, picks pending,
priors known and unknown. At each checkpoint the reference's indices are computed
first, then ``select`` must pick a candidate whose reference index is the highest (up
to rounding: the kernels may sum in another order).
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from evalloc.allocators import (
    MOSS,
    AdaUCB,
    IntervalEstimation,
    KnowledgeGradient,
    Prior,
    moss,
    thompson,
)
from evalloc.allocators.prior_aware import shrunk_mean, standardized, warm_up_order

RULES = {
    "moss": (lambda: MOSS(), "indices"),
    "ada-ucb": (lambda: AdaUCB(), "indices"),
    "kg": (lambda: KnowledgeGradient(), "indices"),
    "ie-pooled": (lambda: IntervalEstimation(std_estimate="pooled"), "upper_bounds"),
    "ie-own": (lambda: IntervalEstimation(std_estimate="own"), "upper_bounds"),
}


def _random_prior(rng: np.random.Generator, k: int, scale: float) -> Prior | None:
    if rng.random() < 0.5:
        return None
    return Prior(
        mean=rng.normal(0.0, scale, k),
        std=rng.uniform(0.05, 2.0, k) * scale,
        known=rng.random(k) < 0.8,
    )


def _checks(name: str, seed: int) -> int:
    """Drive one allocator through a random generation; return the checks made."""
    make, reference = RULES[name]
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 40))
    budget = int(rng.integers(k, 40 * k))
    scale = 10.0 ** rng.uniform(-3, 4)
    offset = rng.normal(0.0, 100.0 * scale)
    means = rng.normal(0.0, scale, k)
    noise = rng.uniform(0.1, 3.0, k) * scale
    alloc = make()
    prior = _random_prior(rng, k, scale) if hasattr(alloc, "skip_z") else None
    alloc.start(k, budget, prior=prior)
    # The candidates that get a first episode; once each has had its pick, the rule decides.
    warm = warm_up_order(prior, k, getattr(alloc, "skip_z", None))
    pending: list[int] = []
    checks = 0
    while alloc.remaining > 0:
        if rng.random() < 0.1 and alloc.remaining > 3:  # picks in flight
            pending.extend(alloc.select_batch(int(rng.integers(1, 4)), rng).tolist())
        stats = alloc.stats
        warmed_up = bool(np.all(stats.count[warm] + stats.pending[warm] > 0))
        if warmed_up and stats.spent > 0 and rng.random() < 0.3:
            want = getattr(alloc, reference)()
            i = alloc.select(rng)
            best = float(np.max(want))
            tol = 1e-9 * max(1.0, abs(best))
            assert want[i] >= best - tol, (
                f"{name} (seed {seed}) picked {i} with reference index {want[i]!r}; "
                f"the highest is {best!r} at {int(np.argmax(want))}"
            )
            checks += 1
        else:
            i = alloc.select(rng)
        pending.append(i)
        while pending and (rng.random() < 0.7 or alloc.remaining == 0):
            j = pending.pop(int(rng.integers(len(pending))))
            alloc.observe(j, offset + means[j] + noise[j] * rng.standard_normal())
    return checks


@pytest.mark.parametrize("name", sorted(RULES))
def test_the_compiled_choice_is_the_references_argmax(name):
    checks = sum(_checks(name, seed) for seed in range(60))
    assert checks > 500  # the checkpoints were reached, past the warm-up


def test_the_check_catches_a_wrong_kernel(monkeypatch):
    """A mutant Ada-UCB kernel (H_i replaced by K n_i, i.e. MOSS's) is caught."""
    import evalloc.allocators.moss as moss

    def mutant(*args):
        k = args[0].shape[0]  # the same state, with MOSS's cache instead of Ada-UCB's
        return moss._moss_argmax(*args[:10], np.zeros(k), np.zeros(k))

    monkeypatch.setattr(moss, "_ada_argmax", mutant)
    with pytest.raises(AssertionError, match="ada-ucb"):
        for seed in range(60):
            _checks("ada-ucb", seed)


@pytest.mark.parametrize("clip", ["ada", "moss"])
def test_thompsons_truncation_is_its_references_clip_index(clip):
    """Thompson sampling's draws are random, but the index each is clipped at is not: the
    compiled truncation the kernel uses equals ``clip_bounds()`` on random states."""
    from evalloc.allocators import ThompsonSampling
    from evalloc.allocators.thompson import _CLIP_CODE, _clip_bounds

    checks = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        k = int(rng.integers(2, 40))
        budget = int(rng.integers(2 * k, 40 * k))
        scale = 10.0 ** rng.uniform(-3, 4)
        means = rng.normal(0.0, scale, k)
        alloc = ThompsonSampling(clip=clip)
        alloc.start(k, budget, prior=_random_prior(rng, k, scale))
        pending: list[int] = []
        while alloc.remaining > 0:
            pending.append(alloc.select(rng))
            while pending and (rng.random() < 0.7 or alloc.remaining == 0):
                j = pending.pop(int(rng.integers(len(pending))))
                alloc.observe(j, means[j] + scale * rng.standard_normal())
            s = alloc.stats
            if s.spent > 1 and rng.random() < 0.2:
                var = s.shared_std() ** 2
                compiled = _clip_bounds(
                    s.mean, s.count, s.pending, alloc._prior_mean, alloc._precision(var),
                    var, _CLIP_CODE[clip], alloc.clip_c, float(s.budget),
                )  # fmt: skip
                np.testing.assert_allclose(compiled, alloc.clip_bounds(), rtol=1e-12, atol=0)
                checks += 1
    assert checks > 200


def test_the_truncation_check_tells_the_two_clips_apart():
    from evalloc.allocators import ThompsonSampling

    bounds = {}
    for clip in ("ada", "moss"):
        alloc = ThompsonSampling(clip=clip)
        alloc.start(3, 60)
        for i, x in [(0, 1.0), (1, 2.0), (2, 0.5), (0, 1.5), (0, 0.7), (1, 2.2)]:
            alloc.record(i, x)
        bounds[clip] = alloc.clip_bounds()
    assert not np.allclose(bounds["ada"], bounds["moss"])


# -- the kept state of MOSS and Ada-UCB against a computation from scratch -------------


@numba.njit
def _plain_moss(mean, count, pending, center, inv_scale, prior_mean, prior_precision, sigma,
                c, horizon):  # fmt: skip
    """MOSS's pick from scratch: every index by ucb_index, in index order."""
    k = mean.shape[0]
    s2 = sigma * sigma
    plain = center == 0.0 and inv_scale == 1.0
    best, best_index = -1, -np.inf
    for i in range(k):
        n0 = prior_precision[i] * s2
        if count[i] == 0 and n0 <= 0.0:
            continue
        m = standardized(mean[i], count[i], center, inv_scale, plain)
        mu = shrunk_mean(n0, prior_mean[i], count[i], m)
        n = n0 + count[i] + pending[i]
        index = moss.ucb_index(mu, sigma, c, horizon, k * n, n)
        if index > best_index:
            best, best_index = i, index
    return best


@numba.njit
def _plain_ada(mean, count, pending, center, inv_scale, prior_mean, prior_precision, sigma,
               c, horizon):  # fmt: skip
    """Ada-UCB's pick from scratch: the counts sorted anew, every index, in index order."""
    k = mean.shape[0]
    s2 = sigma * sigma
    plain = center == 0.0 and inv_scale == 1.0
    n = np.empty(k)
    for i in range(k):
        n0 = prior_precision[i] * s2
        n[i] = n0 + count[i] + pending[i] if (count[i] > 0 or n0 > 0.0) else 0.0
    ranked, root_prefix = moss.ada_ranks(n)
    best, best_index = -1, -np.inf
    for i in range(k):
        if n[i] <= 0.0:
            continue
        n0 = prior_precision[i] * s2
        m = standardized(mean[i], count[i], center, inv_scale, plain)
        mu = shrunk_mean(n0, prior_mean[i], count[i], m)
        h = moss.ada_confidence(n[i], ranked, root_prefix)
        index = moss.ucb_index(mu, sigma, c, horizon, h, n[i])
        if index > best_index:
            best, best_index = i, index
    return best


@pytest.mark.parametrize("name", ["moss", "ada-ucb"])
def test_the_kept_bonuses_pick_what_a_scan_from_scratch_picks(name):
    """MOSS and Ada-UCB keep per-candidate bonuses, sorted counts and bounds between
    picks; over random generations (priors or none, pending picks, record(), ties,
    returns at random scales) every pick is the one a scan from scratch makes, exactly."""
    plain_scan = _plain_moss if name == "moss" else _plain_ada
    checks = 0
    for seed in range(80):
        rng = np.random.default_rng(seed)
        k = int(rng.integers(1, 60))
        budget = int(rng.integers(k, 30 * k + 2))
        scale = 10.0 ** rng.uniform(-3, 4)
        means = rng.normal(0.0, scale, k)
        alloc = MOSS() if name == "moss" else AdaUCB()
        prior = _random_prior(rng, k, scale)
        if prior is not None and rng.random() < 0.5:  # a few priors: counts move one by one
            prior = Prior(mean=prior.mean, std=prior.std, known=rng.random(k) < 0.1)
        alloc.start(k, budget, prior=prior)
        ties = rng.random() < 0.3
        pending: list[int] = []
        while alloc.remaining > 0:
            if rng.random() < 0.05:
                alloc.record(int(rng.integers(k)), float(rng.integers(-2, 3)) * scale)
                continue
            warm = alloc._cursor[0] < alloc._warm.shape[0] or alloc.stats.spent == 0
            if not warm:
                s = alloc.stats
                want = plain_scan(*alloc._index_inputs(), alloc.c, float(s.budget))
            i = alloc.select(rng)
            if not warm:
                assert i == want, f"{name} (seed {seed}) picked {i}; from scratch: {want}"
                checks += 1
            pending.append(i)
            while pending and (rng.random() < 0.6 or alloc.remaining == 0):
                j = pending.pop(int(rng.integers(len(pending))))
                x = float(rng.integers(-2, 3)) if ties else rng.standard_normal()
                alloc.observe(j, means[j] + scale * x)
    assert checks > 3000


def test_the_ranked_counts_are_the_sorted_counts():
    """RankedCounts after random sequences of changes (up, down, many at once, ties,
    zeros, NaN) is what ada_ranks computes from scratch, bit for bit."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        k = int(rng.integers(1, 30))
        ranks = moss.ranked_counts(k)
        for _ in range(int(rng.integers(1, 60))):
            for _ in range(int(rng.choice([1, 1, 2, 12]))):
                i = int(rng.integers(k))
                old = ranks.n[i]
                new = {
                    0: old + 1.0,
                    1: float(rng.integers(0, 5)),
                    2: max(old - 1.0, 0.0),
                    3: rng.uniform(0.0, 5.0),
                    4: np.nan,
                }[int(rng.choice(5, p=[0.5, 0.2, 0.1, 0.18, 0.02]))]
                moss.set_count(ranks, i, new)
            if rng.random() < 0.8:
                ranked, root_prefix = moss.refresh_ranks(ranks)
                want_ranked, want_prefix = moss.ada_ranks(ranks.n)
                np.testing.assert_array_equal(ranked, want_ranked)
                np.testing.assert_array_equal(root_prefix, want_prefix)


def test_the_kept_bonuses_follow_any_sequence_of_counts():
    """Ada-UCB's kernel on arbitrary successive states (counts and pending picks moving
    up and down, one or a few at a time, means changing with them): every pick is the
    scan from scratch's, so the kept bonuses are dropped whenever H_i may have changed."""
    rng = np.random.default_rng(1)
    for _ in range(300):
        k = int(rng.integers(1, 12))
        count = rng.integers(0, 4, k)
        pending = np.zeros(k, dtype=np.int64)
        mean = rng.normal(0.0, 0.3, k)
        precision = np.where(rng.random(k) < 0.2, rng.uniform(0.1, 2.0, k), 0.0)
        prior_mean = rng.normal(0.0, 0.3, k)
        state = AdaUCB()
        state.start(k, 10 * k)
        kept = state._ada_state[5:]
        horizon = float(rng.integers(k, 40 * k))
        for _ in range(60):
            for _ in range(int(rng.choice([1, 1, 2, 3]))):
                i = int(rng.integers(k))
                count[i] = max(count[i] + int(rng.choice([-2, -1, 1, 1, 3])), 0)
                pending[i] = int(rng.integers(0, 3))
                mean[i] = rng.normal(0.0, 0.3)
            sigma = float(rng.choice([0.5, 1.0])) if rng.random() < 0.3 else 1.0
            args = (mean, count, pending, 0.0, 1.0, prior_mean, precision, sigma, 0.3, horizon)
            assert moss._ada_argmax(*args, *kept) == _plain_ada(*args)


@numba.njit
def _plain_thompson(mean, count, m2, pending, prior_mean, prior_precision, noise_var, prior_dof,
                    clip, clip_c, horizon, u, pos):  # fmt: skip
    """Thompson sampling's draw from scratch (the counts sorted anew, every clip index
    computed): the arm and the position in the uniforms."""
    k = mean.shape[0]
    sigma = np.sqrt(noise_var)
    n_eff = np.empty(k)
    ranked, root_prefix = thompson._effective_counts(
        count, pending, prior_precision, noise_var, clip, n_eff
    )
    first, first_mu = -1, -np.inf
    for i in range(k):
        kappa0 = prior_precision[i] * noise_var
        if kappa0 + count[i] > 0.0:
            m = shrunk_mean(kappa0, prior_mean[i], count[i], mean[i])
            if m > first_mu:
                first, first_mu = i, m
    best, best_draw = -1, -np.inf
    for step in range(k + 1):
        i = first if step == 0 else step - 1
        if (step > 0 and i == first) or i < 0:
            continue
        n = float(count[i])
        kappa0 = prior_precision[i] * noise_var
        kappa = kappa0 + n
        if not kappa > 0.0:
            continue
        mu = shrunk_mean(kappa0, prior_mean[i], n, mean[i])
        bound = np.inf
        if clip > 0:
            if not n_eff[i] > 0.0:
                continue
            bound = thompson._clip_bound(mu, sigma, n_eff[i], k, clip, clip_c, horizon, ranked,
                                         root_prefix)  # fmt: skip
            if bound <= best_draw:
                continue
        alpha = 0.5 * prior_dof + 0.5 * n
        d = mean[i] - prior_mean[i]
        beta = 0.5 * prior_dof * noise_var + 0.5 * m2[i] + 0.5 * kappa0 * n * d * d / kappa
        t, pos = thompson._polar_t(u, pos, 2.0 * alpha)
        if np.isnan(t):
            return -1, pos
        draw = min(mu + np.sqrt(beta / (alpha * kappa)) * t, bound)
        if draw > best_draw:
            best, best_draw = i, draw
    return best, pos


@pytest.mark.parametrize("clip", [2, 1])
def test_thompsons_kept_clip_draws_what_a_draw_from_scratch_draws(clip):
    """Thompson sampling's kernel, keeping Ada-UCB's clip bonuses between picks, on
    arbitrary successive states: the same arm from the same uniforms, and the same
    uniforms used, as a draw from scratch."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        k = int(rng.integers(1, 12))
        count = rng.integers(0, 4, k)
        pending = np.zeros(k, dtype=np.int64)
        mean = rng.normal(0.0, 0.3, k)
        m2 = rng.uniform(0.0, 2.0, k) * (count > 1)
        precision = np.where(rng.random(k) < 0.2, rng.uniform(0.1, 2.0, k), 0.0)
        prior_mean = rng.normal(0.0, 0.3, k)
        alloc = thompson.ThompsonSampling()
        alloc.start(k, 10 * k)
        horizon = float(rng.integers(k, 40 * k))
        u = rng.random(4000)
        for _ in range(60):
            grow_only = rng.random() < 0.5
            for _ in range(int(rng.choice([1, 1, 2, 3]))):
                i = int(rng.integers(k))
                step = int(rng.choice([1, 1, 3] if grow_only else [-2, -1, 1, 3]))
                count[i] = max(count[i] + step, 0)
                mean[i] = rng.normal(0.0, 0.3)
                m2[i] = rng.uniform(0.0, 2.0) if count[i] > 1 else 0.0
            pos = int(rng.integers(0, 2000))
            var = float(rng.choice([0.25, 1.0])) if rng.random() < 0.3 else 1.0
            args = (mean, count, m2, pending)
            rest = (prior_mean, precision, var, 4.0, clip, 0.25, horizon, u, pos)
            got = thompson._thompson_draw(*args, 0.0, 1.0, 1.0, *rest, alloc._n, alloc._mu,
                                          alloc._kept)  # fmt: skip
            assert got == _plain_thompson(*args, *rest)
