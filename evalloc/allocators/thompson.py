"""Thompson sampling with an unknown-variance Normal model (Normal-Gamma posterior).

Thompson (1933) sampling plays each arm with the posterior probability that it is the
best: draw one mean per arm from its posterior and play the largest. With Gaussian
returns of unknown mean and variance the conjugate belief is Normal-Gamma (DeGroot,
*Optimal Statistical Decisions*, 1970, Section 9.6; Murphy, "Conjugate Bayesian
analysis of the Gaussian distribution", 2007, Eq. 86-89):

    kappa_n = kappa_0 + n                                           (Eq. 86)
    mu_n    = (kappa_0 mu_0 + n xbar) / kappa_n                     (Eq. 86)
    alpha_n = alpha_0 + n / 2                                       (Eq. 88)
    beta_n  = beta_0 + m2 / 2 + kappa_0 n (xbar - mu_0)^2 / (2 kappa_n)   (Eq. 89)

and the mean's marginal posterior is Student-t with ``2 alpha_n`` degrees of freedom,
location ``mu_n`` and scale ``sqrt(beta_n / (alpha_n kappa_n))`` (Eq. 97 there).

The prior, and why it does not over-explore. With the usual vague priors (kappa_0,
alpha_0 -> 0) an arm with one or two episodes has a t posterior with one or two degrees
of freedom, so heavy-tailed that every weak arm keeps winning draws: TS over-explores
(the choice of prior matters: Honda and Takemura, "Optimality of Thompson sampling for
Gaussian bandits depends on priors", AISTATS 2014). Here the prior is empirical Bayes
across the generation: the noise precision's prior is centred on the generation's
pooled within-candidate variance with ``prior_dof`` pseudo-degrees of freedom
(``alpha_0 = prior_dof / 2``, ``beta_0 = prior_dof * pooled_var / 2``), so a fresh arm's
t has at least ``prior_dof`` degrees of freedom and the scale the other arms show,
while an arm's own spread takes over as its episodes accumulate. The mean's prior is
flat (``kappa_0 = 0``) unless a :class:`~evalloc.allocators.base.Prior` gives one
(``mu_0 = prior.mean``, ``kappa_0 = pooled_var / prior.std^2``, the prior worth that
many episodes). Everything is in units of the returns, so an affine change of the
rewards leaves the choices unchanged for the same random numbers.

Truncation. With 100 candidates and 100 episodes each on average, even this prior
leaves plain TS exploring far too much (on the bandit simulations it loses several
times interval estimation's regret). As in MOTS (Jin, Xu, Shi, Xiao and Gu, "MOTS:
Minimax optimal Thompson sampling", ICML 2021) every draw is clipped at a horizon-aware
upper confidence index, ``min(draw_i, mu_i + sigma sqrt(c log+(e / H_i) / n_i))``: by
default the Ada-UCB index (``H_i = sum_j min(n_i, sqrt(n_i n_j))``; Lattimore, JMLR
2018; see :mod:`evalloc.allocators.moss`) with ``c = 0.25``, or MOSS's (``H_i = K
n_i``). A draw is never more optimistic than the index, so weak candidates stop
winning draws once the horizon cannot repay them, while the contenders keep being
sampled in proportion to their chance of being best.

Draws. Student-t variates come from Bailey's polar method (Bailey, "Polar generation
of random variates with the t-distribution", Mathematics of Computation 62, 1994),
fed by uniforms taken from the caller's generator in blocks: numpy's per-call
``standard_t`` costs about 10 us for K = 100 and numba's unboxing of a Generator about
as much, an order of magnitude above the per-episode budget.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import AFTER_WARM_UP, Prior, StatsRecord
from evalloc.allocators.moss import (
    AdaBonuses,
    ada_bonus,
    ada_bonuses,
    ada_confidence,
    ada_confidence_reference,
    ada_ranks,
    bonus_ceiling,
    note_count,
    open_bonuses,
    ucb_index,
)
from evalloc.allocators.prior_aware import (
    PriorAwareAllocator,
    PriorRecord,
    shrunk_mean,
    standardized,
    usual_pick,
)
from evalloc.core import checks

_BLOCK = 64  # selects' worth of uniforms fetched from the generator at a time
CLIPS = ("ada", "moss", None)
_CLIP_CODE = {None: 0, "moss": 1, "ada": 2}


class ThompsonState(NamedTuple):
    """The per-generation record of :class:`ThompsonSampling`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (m,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    prior: PriorRecord  # the generation's prior (zeros without one)
    n: np.ndarray  # (K,) float64: scratch, effective counts (MOSS's clip)
    mu: np.ndarray  # (K,) float64: scratch, posterior means
    kept: AdaBonuses  # Ada-UCB's clip: its bonuses kept between picks
    uniforms: np.ndarray  # (capacity,) float64: uniforms fetched from the generator
    window: np.ndarray  # (2,) int64: [next unused uniform, uniforms held]
    prior_dof: float  # the noise prior's degrees of freedom
    clip: int  # 0 none, 1 MOSS's index, 2 Ada-UCB's
    clip_c: float  # the clip index's constant


def _needs(k: int) -> tuple[int, int]:
    """``(need, fresh)``: uniforms a draw may use at most, and uniforms fetched per refill."""
    need = 4 * k + 64
    return need, _BLOCK * k + need


class ThompsonSampling(PriorAwareAllocator):
    """Thompson sampling, Normal-Gamma posterior per candidate, empirical-Bayes prior.

    Every candidate (or every one a prior does not rule out) is evaluated once first,
    in index order; then each episode goes to the candidate with the largest draw from
    its posterior of the mean, clipped at its index (see the module docstring).

    Pending picks: ignored by the posterior; every pick of a batch is an independent
    posterior draw, which spreads a batch over the plausible best candidates in
    proportion to their probability of being best. The clip counts them as the index
    rules do (the index narrows as if they had been observed).

    Randomness: uniforms are taken from the ``rng`` given to :meth:`select` in blocks
    of ``64 K``; the same sequence of calls with the same generator gives the same
    picks.

    Args:
        prior_dof: pseudo-degrees of freedom of the noise prior, > 0 (default 4).
        clip: ``"ada"`` (default), ``"moss"`` or ``None`` (plain TS): the index each
            draw is clipped at.
        clip_c: the clip index's constant ``c``, > 0 (default 0.25).
        skip_z: prior interval width for skipping first episodes; ``None`` never skips.

    The defaults were chosen once, on simulations (seeds 0-59 of the three bandit
    families), and are used unchanged for every family and domain.
    """

    name = "thompson"
    state_type = ThompsonState

    def __init__(
        self,
        prior_dof: float = 4.0,
        clip: str | None = "ada",
        clip_c: float = 0.25,
        skip_z: float | None = 2.0,
    ) -> None:
        super().__init__(skip_z=skip_z)
        self.prior_dof = checks.real(
            prior_dof,
            "prior_dof",
            low=0.0,
            low_open=True,
            why="the noise prior's weight in degrees of freedom",
        )
        if clip not in CLIPS:
            raise ValueError(f"clip must be one of {CLIPS}; got {clip!r}")
        self.clip = clip
        self.clip_c = checks.real(clip_c, "clip_c", low=0.0, low_open=True)

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        k = self._stats.n_candidates
        need, fresh = _needs(k)
        self._n = np.empty(k)  # scratch for the kernel
        self._mu = np.empty(k)
        self._kept = ada_bonuses(k)
        # A refill keeps the fewer than `need` unused uniforms and appends `fresh` ones.
        self._uniforms = np.zeros(need - 1 + fresh)
        self._window = np.zeros(2, dtype=np.int64)
        self._state = ThompsonState(
            self._stats.record,
            self._warm,
            self._cursor,
            self._prior_record,
            self._n,
            self._mu,
            self._kept,
            self._uniforms,
            self._window,
            self.prior_dof,
            _CLIP_CODE[self.clip],
            self.clip_c,
        )

    def _record(self) -> ThompsonState:
        return self._state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        s = self._stats
        center, inv_scale, prior_mean, precision, sigma = self._scaled(s.shared_std())
        var = sigma * sigma
        # m2 holds squares times m2_scale**2; m2 * root * root is in the units above
        # (1.0 in the usual range, where m2_scale is 1).
        m2_root = inv_scale / s.m2_scale if s.extreme else 1.0
        need, fresh = _needs(s.n_candidates)
        u, window = self._uniforms, self._window
        while True:
            pos, held = int(window[0]), int(window[1])
            if held - pos < need:
                rest = held - pos
                u[:rest] = u[pos:held]
                rng.random(out=u[rest : rest + fresh])
                pos, held = 0, rest + fresh
                window[:] = pos, held
            arm, after = _thompson_draw(
                s.mean,
                s.count,
                s.m2,
                s.pending,
                center,
                inv_scale,
                m2_root,
                prior_mean,
                precision,
                var,
                self.prior_dof,
                _CLIP_CODE[self.clip],
                self.clip_c,
                float(s.budget),
                u[:held],
                pos,
                self._n,
                self._mu,
                self._kept,
            )
            if arm >= 0:
                window[0] = after
                return int(arm)
            window[0] = held  # ran dry (vanishingly rare): refill

    def clip_bounds(self) -> np.ndarray:
        """The index each draw is clipped at (module docstring), in plain numpy: the
        readable reference for the kernel's truncation.

        Returns:
            (K,) float64 ``mu_n + sigma sqrt(c log+(e / H_i) / n_i)``, with ``n_i`` the
            prior's pseudo-episodes, the episodes and the pending picks; -inf for
            candidates with neither a return nor a prior; +inf everywhere without a clip.
        """
        s = self.stats
        k = s.n_candidates
        if self.clip is None:
            return np.full(k, np.inf)
        sigma, n, mu, eligible = self._posterior()
        h = k * n if self.clip == "moss" else ada_confidence_reference(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            width = np.sqrt(self.clip_c * np.maximum(0.0, np.log(s.budget / h)) / n)
        return np.where(eligible & (n > 0.0), mu + sigma * width, -np.inf)

    def posterior(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The Normal-Gamma posterior parameters, Eq. 86-89, in plain numpy.

        Returns:
            ``(mu_n, kappa_n, alpha_n, beta_n)``, each (K,) float64, for the current
            empirical-Bayes prior. Candidates with neither a return nor a prior have
            ``kappa_n == 0``.
        """
        s = self.stats
        sigma = s.shared_std()
        var = sigma * sigma  # (inf rather than OverflowError for extreme returns)
        with np.errstate(over="ignore"):
            m2 = s.m2 / s.m2_scale**2  # the squares themselves (inf beyond floats)
        return normal_gamma_posterior(
            s.count,
            s.mean,
            m2,
            self._prior_mean,
            self._precision(var) * var,
            np.full(s.n_candidates, self.prior_dof / 2.0),
            np.full(s.n_candidates, self.prior_dof * var / 2.0),
        )

    def __repr__(self) -> str:
        return (
            f"ThompsonSampling(prior_dof={self.prior_dof}, clip={self.clip!r}, "
            f"clip_c={self.clip_c}, skip_z={self.skip_z})"
        )


def normal_gamma_posterior(
    count: np.ndarray,
    mean: np.ndarray,
    m2: np.ndarray,
    mu0: np.ndarray,
    kappa0: np.ndarray,
    alpha0: np.ndarray,
    beta0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Normal-Gamma posterior from sufficient statistics (count, mean, m2), Eq. 86-89.

    Args:
        count, mean, m2: (K,) per-arm episodes, sample mean, sum of squared deviations.
        mu0, kappa0, alpha0, beta0: (K,) prior parameters (kappa0 may be 0: flat).

    Returns:
        ``(mu_n, kappa_n, alpha_n, beta_n)``.
    """
    n = np.asarray(count, dtype=np.float64)
    kappa = kappa0 + n  # Eq. (86)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = np.where(kappa > 0, (kappa0 * mu0 + n * mean) / kappa, mu0)  # Eq. (86)
        shrink = np.where(kappa > 0, kappa0 * n / kappa, 0.0)
    alpha = alpha0 + n / 2.0  # Eq. (88)
    beta = beta0 + m2 / 2.0 + shrink * (mean - mu0) ** 2 / 2.0  # Eq. (89)
    return mu, kappa, alpha, beta


def normal_gamma_update(
    mu: float, kappa: float, alpha: float, beta: float, x: float
) -> tuple[float, float, float, float]:
    """One observation ``x`` into a Normal-Gamma belief (Eq. 86-89 with n = 1).

    Sequential application equals :func:`normal_gamma_posterior` on the whole batch.
    """
    k1 = kappa + 1.0
    return (
        (kappa * mu + x) / k1,
        k1,
        alpha + 0.5,
        beta + kappa * (x - mu) ** 2 / (2.0 * k1),
    )


@numba.njit(cache=True, inline="always")
def _polar_t(u: np.ndarray, pos: int, dof: float) -> tuple[float, int]:
    """A Student-t variate with ``dof`` degrees of freedom (Bailey 1994), from uniforms
    ``u[pos:]``; returns the variate and the new position (NaN if ``u`` ran dry)."""
    n = u.shape[0]
    while pos + 1 < n:
        a = 2.0 * u[pos] - 1.0
        b = 2.0 * u[pos + 1] - 1.0
        pos += 2
        w = a * a + b * b
        if 0.0 < w <= 1.0:
            # t = a sqrt(dof (w^(-2/dof) - 1) / w); expm1 keeps large dof accurate
            return a * math.sqrt(dof * math.expm1(-2.0 / dof * math.log(w)) / w), pos
    return math.nan, pos


@numba.njit(cache=True, inline="always")
def _effective_counts(
    count: np.ndarray,
    pending: np.ndarray,
    prior_precision: np.ndarray,
    noise_var: float,
    clip: int,
    n_eff: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Fill ``n_eff`` (prior, episodes and pending picks; 0 without a return or prior);
    for Ada-UCB's clip (``clip == 2``) return :func:`~evalloc.allocators.moss.ada_ranks`
    of it (what ``H_i`` reads)."""
    k = count.shape[0]
    for i in range(k):
        kappa0 = prior_precision[i] * noise_var
        n_eff[i] = kappa0 + count[i] + pending[i] if kappa0 + count[i] > 0.0 else 0.0
    if clip == 2:
        return ada_ranks(n_eff)
    return n_eff, np.zeros(k + 1)  # only Ada-UCB's clip reads them


@numba.njit(cache=True, inline="always")
def _clip_bound(
    mu: float,
    sigma: float,
    ni: float,
    k: int,
    clip: int,
    clip_c: float,
    horizon: float,
    ranked: np.ndarray,
    root_prefix: np.ndarray,
) -> float:
    """The index a draw is clipped at: MOSS's (``clip == 1``, H = K n_i) or Ada-UCB's
    (``clip == 2``, H_i = sum_j min(n_i, sqrt(n_i n_j)))."""
    h = k * ni if clip == 1 else ada_confidence(ni, ranked, root_prefix)
    return ucb_index(mu, sigma, clip_c, horizon, h, ni)


@numba.njit(cache=True)
def _clip_bounds(
    mean: np.ndarray,
    count: np.ndarray,
    pending: np.ndarray,
    prior_mean: np.ndarray,
    prior_precision: np.ndarray,
    noise_var: float,
    clip: int,
    clip_c: float,
    horizon: float,
) -> np.ndarray:
    """Every candidate's clip index as :func:`_thompson_draw` computes it (plain range:
    returns in their own units); -inf for candidates with neither a return nor a prior."""
    k = mean.shape[0]
    n_eff = np.empty(k)
    ranked, root_prefix = _effective_counts(count, pending, prior_precision, noise_var, clip, n_eff)
    sigma = math.sqrt(noise_var)
    out = np.full(k, -np.inf)
    for i in range(k):
        kappa0 = prior_precision[i] * noise_var
        kappa = kappa0 + count[i]
        if kappa > 0.0 and n_eff[i] > 0.0:
            mu = shrunk_mean(kappa0, prior_mean[i], count[i], mean[i])
            out[i] = _clip_bound(mu, sigma, n_eff[i], k, clip, clip_c, horizon, ranked, root_prefix)
    return out


@numba.njit(cache=True)
def _thompson_draw(
    mean: np.ndarray,
    count: np.ndarray,
    m2: np.ndarray,
    pending: np.ndarray,
    center: float,
    inv_scale: float,
    m2_root: float,
    prior_mean: np.ndarray,
    prior_precision: np.ndarray,
    noise_var: float,
    prior_dof: float,
    clip: int,
    clip_c: float,
    horizon: float,
    u: np.ndarray,
    pos: int,
    n_eff: np.ndarray,
    mus: np.ndarray,
    kept: AdaBonuses,
) -> tuple[int, int]:
    """argmax of one posterior draw per eligible arm, each clipped at the arm's MOSS
    (``clip == 1``) or Ada-UCB (``clip == 2``) index; (-1, pos) if the uniforms ran out.

    Returns enter as ``(mean - center) * inv_scale`` and ``m2 * m2_root * m2_root``
    (exact for 0, 1 and 1), in the units of the priors and ``noise_var``. ``n_eff`` and
    ``mus`` are scratch; Ada-UCB's clip keeps its bonuses in ``kept``
    (:class:`~evalloc.allocators.moss.AdaBonuses`)."""
    k = mean.shape[0]
    plain = center == 0.0 and inv_scale == 1.0
    alpha0 = 0.5 * prior_dof
    beta0 = 0.5 * prior_dof * noise_var
    sigma = math.sqrt(noise_var)
    ada = clip == 2
    if ada:
        n_eff = kept.ranks.n  # the effective counts of this pick, as note_count keeps them
    width, cap, rank = kept.width, kept.cap, kept.rank
    ranked, root_prefix = n_eff, n_eff  # (read by Ada-UCB's clip only)
    grew = False
    # The index bounds each clipped draw, so an arm whose bound is below the best draw
    # so far cannot win: it is skipped without a draw (the pick's distribution is
    # unchanged). Drawing the arm with the highest posterior mean first makes most
    # arms skippable, so a select costs a few t-draws instead of K. With Ada-UCB's
    # clip, a bound on the index (moss.bonus_ceiling, no log) is tried before the index.
    first = -1
    first_mu = -np.inf
    for i in range(k):
        kappa0 = prior_precision[i] * noise_var
        eligible = kappa0 + count[i] > 0.0
        ni = kappa0 + count[i] + pending[i] if eligible else 0.0
        if ada:
            if ni != n_eff[i]:
                note_count(kept, i, ni, clip_c, horizon)
        else:
            n_eff[i] = ni
        if eligible:
            x = standardized(mean[i], count[i], center, inv_scale, plain)
            m = shrunk_mean(kappa0, prior_mean[i], count[i], x)  # Eq. (86)
            mus[i] = m
            if m > first_mu:
                first, first_mu = i, m
    if ada:
        ranked, root_prefix = open_bonuses(kept)
        grew = kept.ranks.stale[2] == 0
    best = -1
    best_draw = -np.inf
    for step in range(k + 1):
        if step == 0:
            i = first
        else:
            i = step - 1
            if i == first:
                continue
        if i < 0:
            continue
        n = float(count[i])
        kappa0 = prior_precision[i] * noise_var
        kappa = kappa0 + n  # Eq. (86)
        if not kappa > 0.0:
            continue
        mu = mus[i]
        bound = np.inf
        if clip > 0:  # MOTS: never more optimistic than the index
            ni = n_eff[i]
            if not ni > 0.0:
                continue
            if ada:
                if rank[i] == k and mu + sigma * bonus_ceiling(width[i], cap[i], grew) <= best_draw:
                    continue  # the index is at most this bound
                bound = mu + sigma * ada_bonus(kept, i, clip_c, horizon, ranked, root_prefix)
            else:
                bound = _clip_bound(mu, sigma, ni, k, clip, clip_c, horizon, n_eff, n_eff)
            if bound <= best_draw:
                continue
        x = standardized(mean[i], n, center, inv_scale, plain)
        alpha = alpha0 + 0.5 * n  # Eq. (88)
        d = x - prior_mean[i]
        beta = beta0 + 0.5 * (m2[i] * m2_root * m2_root) + 0.5 * kappa0 * n * d * d / kappa  # (89)
        t, pos = _polar_t(u, pos, 2.0 * alpha)
        if math.isnan(t):
            return -1, pos
        draw = min(mu + math.sqrt(beta / (alpha * kappa)) * t, bound)  # Student-t, Eq. (97)
        if draw > best_draw:
            best = i
            best_draw = draw
    return best, pos


@numba.njit(cache=True)
def _choose_compiled(state: ThompsonState, rng: np.random.Generator) -> int:
    """:meth:`ThompsonSampling._choose_after_warm_up` in the usual range: the same
    uniforms, fetched in the same blocks (numba's ``rng.random()`` is numpy's)."""
    s = state.stats
    i, sigma, precision = usual_pick(s, state.warm, state.cursor, state.prior)
    if i != AFTER_WARM_UP:
        return i
    var = sigma * sigma
    k = s.counts.shape[0]
    need = 4 * k + 64
    fresh = _BLOCK * k + need
    u, window = state.uniforms, state.window
    while True:
        pos, held = window[0], window[1]
        if held - pos < need:
            rest = held - pos
            for j in range(rest):  # to the front, left to right: never overwrites a source
                u[j] = u[pos + j]
            for j in range(fresh):
                u[rest + j] = rng.random()
            pos, held = 0, rest + fresh
            window[0], window[1] = pos, held
        arm, after = _thompson_draw(s.mean, s.counts, s.m2, s.pending, 0.0, 1.0, 1.0,
                                    state.prior.mean, precision, var, state.prior_dof,
                                    state.clip, state.clip_c, float(s.budget), u[:held], pos,
                                    state.n, state.mu, state.kept)  # fmt: skip
        if arm >= 0:
            window[0] = after
            return arm
        window[0] = held


@numba.njit(cache=True)
def _observe_compiled(state: ThompsonState, i: int, x: float) -> None:
    pass  # the statistics are all the rule reads


compiled_rule.register(ThompsonState, _choose_compiled, _observe_compiled)
