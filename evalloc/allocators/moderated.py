"""Interval estimation with moderated deviations: each candidate's deviation shrunk
toward the generation's by its degrees of freedom (empirical-Bayes variance
moderation; Smyth, "Linear models and empirical Bayes methods for assessing
differential expression in microarray experiments", Statistical Applications in
Genetics and Molecular Biology 3(1), Article 3, 2004).

Interval estimation (Whiteson and Stone 2006, Algorithm 3) needs each candidate's
noise, and its two readings fail in opposite places (docs/design.md, "Own or pooled
deviation"): the candidate's own deviation is itself noise at two to five episodes
(NEAT's relatives have similar noise, and a pooled deviation serves them better), while
one pooled deviation for all is wrong by an order of magnitude when the candidates'
noise differs that much (the bimodal bandits). Smyth's model reads the generation as
what it is, many candidates whose variances are drawn from one distribution: candidate
i's sample variance s_i^2 on d_i = n_i - 1 degrees of freedom, and the prior

    1 / sigma_i^2  ~  chi^2_{d0} / (d0 s0^2),

whose hyperparameters d0 (how alike the candidates' noise is, in degrees of freedom)
and s0^2 (its typical level) are estimated from the generation itself. The posterior
variance is (Smyth 2004, Eq. 9)

    s~_i^2 = (d0 s0^2 + d_i s_i^2) / (d0 + d_i),

the pooled level at two episodes when the candidates' noise is alike (d0 large), the
candidate's own at fifty, and nearly its own already at two when the noise differs
widely (d0 small). The hyperparameters come from the moments of the log variances
(Smyth 2004, Section 6.2): with ``e_i = log s_i^2 - psi(d_i / 2) + log(d_i / 2)``
(psi the digamma function), mean ``ebar`` and sample variance ``v``,

    psi'(d0 / 2) = v - mean_i psi'(d_i / 2)                                (Eq. 12)
    s0^2 = exp(ebar + psi(d0 / 2) - log(d0 / 2))                           (Eq. 13)

and d0 = infinity (all candidates one level, ``s0^2 = exp(ebar)``) when the right
side of Eq. 12 is not positive. Everything is in units of the returns: an affine change
``a r + b`` (a > 0) leaves d0 unchanged and multiplies s0 by ``a``, so the choices do not
change and one setting serves every domain.

Returns that repeat exactly (integer step counts, a fixed failure return) give some
candidates a sample variance of 0, whose logarithm says nothing about the spread
(limma, Smyth's implementation, floors them); here they are left out of the fit and
moderated like any other, to ``d0 s0^2 / (d0 + d_i)``.

The index is Algorithm 3's, ``mean_i + z s~_i / sqrt(n_i)`` with the paper's
``alpha = 20`` (z = 1.2816), so with d0 = infinity this is interval estimation with the
pooled deviation and with d0 = 0 interval estimation with the own deviation
(``std_estimate="own"``, the paper's Algorithm 3).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import AFTER_WARM_UP, Prior, StatsRecord, WarmUpAllocator
from evalloc.allocators.interval_estimation import confidence_z

#: Fewest candidates with a spread (two episodes, a nonzero sample variance) for a fit
#: of (d0, s0^2); with fewer, the generation's shared deviation serves every candidate,
#: as in interval estimation.
MIN_FIT = 3


class ModeratedState(NamedTuple):
    """The per-generation record of :class:`ModeratedIntervalEstimation`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (K,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    z: float  # the bound's width in standard errors


class ModeratedIntervalEstimation(WarmUpAllocator):
    """Algorithm 3 with each candidate's deviation moderated toward the generation's.

    One episode each in index order, then the highest ``mean + z s~ / sqrt(n)``, with
    s~ the moderated deviation of the module docstring: its prior (d0, s0^2) is fitted
    before every choice to the candidates that have a spread (at least two episodes and
    a nonzero sample variance), at least :data:`MIN_FIT` of them; before that, s~ is the
    generation's shared deviation (:meth:`~evalloc.allocators.base.RunningStats.shared_std`)
    for every candidate, as in interval estimation. Ties go to the lowest index.

    Pending picks: counted in n (the bound narrows as if they had been observed, the
    mean and the deviation unchanged), as in interval estimation.

    Args:
        alpha: the interval is a (100 - alpha)% confidence interval, in (0, 100);
            default 20, the paper's (z = 1.2816), the one setting used everywhere.

    Example::

        alloc = ModeratedIntervalEstimation()
        alloc.start(100, budget=10_000)
        i = alloc.select(rng); alloc.observe(i, -64.0)
        d0, s0 = alloc.variance_prior()      # how alike the candidates' noise is
    """

    name = "moderated-ie"
    state_type = ModeratedState

    def __init__(self, alpha: float = 20.0) -> None:
        super().__init__()
        self.alpha, self.z = confidence_z(alpha)  # interval estimation's own check and z

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        self._state = ModeratedState(self._stats.record, self._warm, self._cursor, self.z)

    def _record(self) -> ModeratedState:
        return self._state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        s = self._stats
        d0, s0 = _fit_prior(s.count, s.m2, s.m2_scale)
        if d0 < 0.0:  # too few candidates with a spread: the shared deviation
            d0, s0 = math.inf, s.shared_std()
        return int(_highest_bound(s.mean, s.count, s.pending, s.m2, s.m2_scale, self.z, d0, s0))

    def variance_prior(self) -> tuple[float, float]:
        """The fitted prior of the candidates' variances, in plain numpy and scipy (the
        readable reference for the kernel's fit).

        Returns:
            ``(d0, s0)``: the prior's degrees of freedom (``inf`` when the candidates'
            noise is alike, or when fewer than :data:`MIN_FIT` candidates have a
            spread) and its scale in units of the returns (then the shared deviation).
        """
        s = self.stats
        d0, s0 = fit_variance_prior(s.count, s.m2 / s.m2_scale**2)
        if math.isnan(d0):
            return math.inf, s.shared_std()
        return d0, s0

    def moderated_std(self) -> np.ndarray:
        """(K,) float64 s~ of every candidate (module docstring), in plain numpy; NaN
        for candidates with no episode."""
        s = self.stats
        d0, s0 = self.variance_prior()
        m2 = s.m2 / s.m2_scale**2
        d = np.maximum(s.count - 1, 0)
        if math.isinf(d0):
            out = np.full(s.n_candidates, s0)
        else:
            out = np.sqrt((d0 * s0**2 + m2) / (d0 + d))  # Smyth 2004, Eq. 9
        return np.where(s.count > 0, out, np.nan)

    def upper_bounds(self) -> np.ndarray:
        """(K,) float64 ``mean + z s~ / sqrt(count + pending)`` for candidates with a
        return, -inf for the others: the readable reference for the kernel's choice."""
        s = self.stats
        n = np.maximum(s.count + s.pending, 1)
        bound = s.mean + self.z * self.moderated_std() / np.sqrt(n)  # Algorithm 3, line 6
        return np.where(s.count > 0, bound, -np.inf)

    def __repr__(self) -> str:
        return f"ModeratedIntervalEstimation(alpha={self.alpha})"


def fit_variance_prior(count: np.ndarray, m2: np.ndarray) -> tuple[float, float]:
    """Smyth's (2004, Section 6.2) moment estimates of the variances' prior.

    Args:
        count: (K,) episodes per candidate.
        m2: (K,) sums of squared deviations from each candidate's mean.

    Returns:
        ``(d0, s0)``, d0 possibly ``inf``; ``(nan, nan)`` when fewer than
        :data:`MIN_FIT` candidates have two episodes and a nonzero sample variance.
    """
    from scipy import optimize, special  # the reference only: not on import

    fit = (count >= 2) & (m2 > 0.0)
    if fit.sum() < MIN_FIT:
        return math.nan, math.nan
    d = (count[fit] - 1).astype(np.float64)
    e = np.log(m2[fit] / d) - special.digamma(d / 2) + np.log(d / 2)
    excess = e.var(ddof=1) - special.polygamma(1, d / 2).mean()  # Eq. 12, right side
    if excess <= 0.0:
        return math.inf, math.sqrt(math.exp(e.mean()))
    half = optimize.brentq(lambda x: special.polygamma(1, x) - excess, 1e-8, 1e8, xtol=1e-14)
    d0 = 2.0 * half
    s0_squared = math.exp(e.mean() + special.digamma(half) - math.log(half))  # Eq. 13
    return d0, math.sqrt(s0_squared)


# --------------------------------------------------------------------- kernels
# numba cannot call scipy.special, so the polygamma functions are written out: the
# recurrences psi(x) = psi(x + 1) - 1/x (and their derivatives) up to x >= 6, then the
# asymptotic series (Abramowitz and Stegun 6.3.18, 6.4.12), good to 1e-8 relative: far
# below the error of the fit itself.


@numba.njit(cache=True)
def _digamma(x: float) -> float:
    r = 0.0
    while x < 6.0:
        r -= 1.0 / x
        x += 1.0
    f = 1.0 / (x * x)
    return r + math.log(x) - 0.5 / x - f * (1.0 / 12 - f * (1.0 / 120 - f * (1.0 / 252)))


@numba.njit(cache=True)
def _trigamma(x: float) -> float:
    r = 0.0
    while x < 6.0:
        r += 1.0 / (x * x)
        x += 1.0
    f = 1.0 / (x * x)
    return r + 1.0 / x + 0.5 * f + (f / x) * (1.0 / 6 - f * (1.0 / 30 - f * (1.0 / 42 - f / 30)))


@numba.njit(cache=True)
def _tetragamma(x: float) -> float:
    r = 0.0
    while x < 6.0:
        r -= 2.0 / (x * x * x)
        x += 1.0
    f = 1.0 / (x * x)
    return r - f * (1.0 + 1.0 / x + f * (0.5 - f * (1.0 / 6 - f * (1.0 / 6 - f * 0.3))))


@numba.njit(cache=True)
def _inverse_trigamma(y: float) -> float:
    """x with psi'(x) = y > 0: Smyth's Newton iteration (limma's trigammaInverse), which
    starts below the root and rises to it monotonically."""
    if y > 1e7:
        return 1.0 / math.sqrt(y)
    if y < 1e-6:
        return 1.0 / y
    x = 0.5 + 1.0 / y
    for _ in range(60):
        tri = _trigamma(x)
        step = tri * (1.0 - tri / y) / _tetragamma(x)
        x += step
        if -step / x < 1e-12:
            break
    return x


@numba.njit(cache=True)
def _fit_prior(count: np.ndarray, m2: np.ndarray, m2_scale: float) -> tuple[float, float]:
    """:func:`fit_variance_prior` in compiled code, on ``m2`` that holds squared
    deviations times ``m2_scale ** 2``; ``(-1, -1)`` when too few candidates fit."""
    g = 0
    total = 0.0
    for i in range(count.shape[0]):
        if count[i] >= 2 and m2[i] > 0.0:
            g += 1
    if g < MIN_FIT:
        return -1.0, -1.0
    e = np.empty(g)
    tri = 0.0
    j = 0
    for i in range(count.shape[0]):
        if count[i] >= 2 and m2[i] > 0.0:
            h = 0.5 * (count[i] - 1)
            e[j] = math.log(m2[i] / (2.0 * h)) - _digamma(h) + math.log(h)
            total += e[j]
            tri += _trigamma(h)
            j += 1
    ebar = total / g
    var = 0.0
    for j in range(g):
        var += (e[j] - ebar) ** 2
    excess = var / (g - 1) - tri / g  # Eq. 12, right side
    log_scale = math.log(m2_scale)
    if excess <= 0.0:
        return math.inf, math.exp(0.5 * ebar - log_scale)
    half = _inverse_trigamma(excess)
    log_s0_squared = ebar + _digamma(half) - math.log(half)  # Eq. 13
    return 2.0 * half, math.exp(0.5 * log_s0_squared - log_scale)


@numba.njit(cache=True)
def _highest_bound(
    mean: np.ndarray,
    count: np.ndarray,
    pending: np.ndarray,
    m2: np.ndarray,
    m2_scale: float,
    z: float,
    d0: float,
    s0: float,
) -> int:
    """argmax over ``count > 0`` of ``mean + z s~ / sqrt(count + pending)``; s0 is in
    units of the returns, ``m2`` holds squared deviations times ``m2_scale ** 2``."""
    best = -1
    best_bound = -np.inf
    prior = d0 * (s0 * m2_scale) ** 2  # d0 s0^2 in m2's units
    for i in range(mean.shape[0]):
        c = count[i]
        if c == 0:
            continue
        if d0 == np.inf:
            sigma = s0
        else:
            sigma = math.sqrt((prior + m2[i]) / (d0 + (c - 1))) / m2_scale  # Eq. 9
        bound = mean[i] + z * sigma / math.sqrt(c + pending[i])  # Algorithm 3, line 6
        if bound > best_bound:
            best = i
            best_bound = bound
    return best


@numba.njit(cache=True)
def _choose_compiled(state: ModeratedState, rng: np.random.Generator) -> int:
    """``_choose``: the warm-up, then the fit and the bound, the kernels ``select`` calls."""
    stats = state.stats
    i = compiled_rule.warm_up_pick(stats, state.warm, state.cursor)
    if i != AFTER_WARM_UP:
        return i
    m2_scale = stats.totals[1]
    d0, s0 = _fit_prior(stats.counts, stats.m2, m2_scale)
    if d0 < 0.0:  # too few candidates with a spread: the shared deviation
        d0 = math.inf
        s0 = compiled_rule.shared_std(stats)
        if s0 < 0.0:
            return compiled_rule.ASK_SHARED_STD
    return _highest_bound(
        stats.mean, stats.counts, stats.pending, stats.m2, m2_scale, state.z, d0, s0
    )


@numba.njit(cache=True)
def _observe_compiled(state: ModeratedState, i: int, x: float) -> None:
    pass  # the statistics are all the rule reads


compiled_rule.register(ModeratedState, _choose_compiled, _observe_compiled)
