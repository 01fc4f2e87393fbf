"""Allocators that read a prior: a warm-up that may skip weak lineages, and the prior
as Gaussian pseudo-observations.

The paper's allocators treat every generation as a fresh bandit (Whiteson and Stone,
GECCO 2006, Section 3). A prior hook (:mod:`evalloc.priors`) may tell the allocator
what the candidates' parents earned; :class:`PriorAwareAllocator` is the base of the
index rules that use it (MOSS, Ada-UCB, the knowledge gradient, Thompson sampling, the
Kalman knowledge gradient).
"""

from __future__ import annotations

import math
import sys
from typing import Any, NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import AFTER_WARM_UP, EXTREME, WIDE, WarmUpAllocator
from evalloc.core import checks
from evalloc.core.records import Prior


class PriorRecord(NamedTuple):
    """The prior part of a prior-aware rule's record (:mod:`evalloc.allocators.compiled_rule`)."""

    mean: np.ndarray  # (K,) float64: prior means, 0 where none
    precision: np.ndarray  # (K,) float64: 1 / prior std ** 2, 0 where none
    capped: np.ndarray  # (K,) float64: scratch, precision capped at budget / K pseudo-episodes
    given: bool  # whether the generation has a prior
    extreme: bool  # prior means or stds beyond WIDE: the Python rules standardize


def warm_up_order(prior: Prior | None, n_candidates: int, skip_z: float | None) -> np.ndarray:
    """Which candidates get a mandatory first episode, in the order they get it.

    Without a prior (or ``skip_z=None``): all, in index order (the paper's warm-up).
    With one: candidate i is skipped when its prior upper bound lies below the best
    prior lower bound, ``m_i + z s_i < max_j (m_j - z s_j)``: with prior confidence it
    is worse than some other candidate. The others keep their first episode, in index
    order. The candidate with the best lower bound is never skipped.

    Args:
        prior: the generation's prior or ``None``.
        n_candidates: K.
        skip_z: the width ``z`` of the prior intervals; ``None`` never skips.

    Returns:
        (m,) int64 candidate indices.
    """
    if prior is None or skip_z is None:
        return np.arange(n_candidates, dtype=np.int64)
    known = prior.known
    # Priors near the float range may overflow to an infinite bound: an interval wider
    # than every float, which rightly skips nothing and is never the best lower bound.
    with np.errstate(over="ignore"):
        upper = prior.mean + skip_z * prior.std
        lower = np.where(known, prior.mean - skip_z * prior.std, -np.inf)
    skip = known & (upper < lower.max())
    return np.flatnonzero(~skip).astype(np.int64)


Scaled = tuple[float, float, np.ndarray, np.ndarray, float]
"""``(center, inv_scale, prior_mean, precision, sigma)``: returns and priors in the units
a rule's kernel computes in. A return ``x`` enters as ``(x - center) * inv_scale``
(``center = 0`` and ``inv_scale = 1`` in the usual range, where that is exact);
``prior_mean`` (K,) and ``precision`` (K,, capped) are the priors in those units (0
where none), ``sigma`` the noise scale. A plain tuple: this is built before every pick."""


@numba.njit(cache=True, inline="always")
def standardized(x: float, n: float, center: float, inv_scale: float, plain: bool) -> float:
    """A candidate's mean ``x`` (of ``n`` episodes) in a kernel's units: as it is when
    ``plain`` (``center == 0`` and ``inv_scale == 1``, where the mean of no episode is
    0), else ``(x - center) * inv_scale``, 0 for no episode."""
    if plain:
        return x
    return (x - center) * inv_scale if n > 0 else 0.0


@numba.njit(cache=True, inline="always")
def shrunk_mean(n0: float, prior_mean: float, n: float, x: float) -> float:
    """The posterior mean of a candidate with mean ``x`` of ``n`` episodes and a prior
    mean worth ``n0`` pseudo-episodes: ``(n0 m + n xbar) / (n0 + n)`` (the conjugate
    normal update; Murphy 2007, Eq. 86, ``kappa_0 = n0``). The one copy the compiled
    index rules share; :meth:`PriorAwareAllocator._posterior` is its numpy form."""
    return (n0 * prior_mean + n * x) / (n0 + n)


class PriorAwareAllocator(WarmUpAllocator):
    """Base for allocators that use a :class:`Prior`: a warm-up that may skip weak
    lineages, and the prior as Gaussian pseudo-observations.

    Warm-up: :class:`~evalloc.allocators.base.WarmUpAllocator`'s, over the candidates
    from :func:`warm_up_order` (weak lineages may be skipped); then
    :meth:`_choose_after_warm_up` decides.

    Prior as pseudo-observations: candidate i's prior ``N(m_i, s_i^2)`` is worth
    ``n0_i = sigma^2 / s_i^2`` episodes at the generation's noise scale sigma
    (``RunningStats.shared_std``), so its posterior mean is
    ``(n0_i m_i + n_i xbar_i) / (n0_i + n_i)`` and its effective count ``n0_i + n_i``
    (the conjugate normal update with known variance). A prior is worth at most the
    generation's average share of episodes, ``n0_i <= budget / K``, so that the
    episodes can overrule a prior that is confidently wrong. Subclasses read
    ``self._prior_mean`` and :meth:`_precision` (``1 / s_i^2`` capped so, 0 for no
    prior).

    Any finite returns: the index rules are affine-equivariant (an affine change of
    the returns changes every index alike), so when returns or priors are beyond
    :data:`~evalloc.allocators.base.WIDE` in magnitude, or the noise below ``1 / WIDE``,
    the rules compute on standardized returns instead (:meth:`_scaled`), where nothing
    overflows; in the usual range they compute on the returns as they are, bit for bit.

    Args:
        skip_z: prior interval width for skipping first episodes (see
            :func:`warm_up_order`); ``None`` never skips.
    """

    def __init__(self, skip_z: float | None = 2.0) -> None:
        super().__init__()
        if skip_z is not None:
            skip_z = checks.real(skip_z, "skip_z", low=0.0, why="or None never to skip")
        self.skip_z = skip_z

    def _warm_up_order(self, prior: Prior | None) -> np.ndarray:
        return warm_up_order(prior, self._stats.n_candidates, self.skip_z)

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        k = self._stats.n_candidates
        self._prior = prior
        if prior is None:
            self._prior_mean = np.zeros(k)
            self._prior_precision = np.zeros(k)
            self._prior_known = np.zeros(k, bool)
            self._prior_std = np.full(k, np.inf)
            self._prior_extreme = False
        else:
            known = prior.known
            # A zero prior std means certainty; keep it finite for the arithmetic.
            std = np.maximum(prior.std, 1e-12 * (np.abs(prior.mean) + 1.0))
            self._prior_mean = np.where(known, prior.mean, 0.0)
            with np.errstate(over="ignore", under="ignore"):
                self._prior_precision = np.where(known, 1.0 / std**2, 0.0)
            self._prior_known = known
            self._prior_std = np.where(known, std, np.inf)
            wide = np.concatenate([np.abs(prior.mean[known]), std[known], 1.0 / std[known]])
            self._prior_extreme = bool(wide.size) and float(wide.max()) > WIDE
        self._prior_record = PriorRecord(
            self._prior_mean,
            self._prior_precision,
            np.empty(k),
            prior is not None,
            self._prior_extreme,
        )

    def _precision(self, noise_var: float) -> np.ndarray:
        """(K,) prior precisions, capped at ``budget / K`` pseudo-episodes of noise
        variance ``noise_var``."""
        if self._prior is None or noise_var <= 0.0:
            return self._prior_precision
        s = self._stats
        return np.minimum(self._prior_precision, s.budget / s.n_candidates / noise_var)

    def _scaled(self, sigma: float) -> Scaled:
        """What the compiled rules take: returns as they are in the usual range,
        standardized (centred on the middle of the candidates' means and divided by the
        larger of their half-range and ``sigma``) beyond it, so that any finite return
        works.

        Args:
            sigma: the generation's noise scale (``RunningStats.shared_std``).
        """
        if not (self._stats.extreme or self._prior_extreme or 0.0 < sigma < 1.0 / WIDE):
            # the usual range (tested inline: this runs before every pick)
            return (0.0, 1.0, self._prior_mean, self._precision(sigma * sigma), sigma)
        s = self._stats
        center, inv_scale = self._units(sigma)
        if center == 0.0 and inv_scale == 1.0:
            return (0.0, 1.0, self._prior_mean, self._precision(sigma * sigma), sigma)
        known = self._prior_known
        sigma = min(sigma, sys.float_info.max)  # inf when the true spread exceeds floats
        scale = 1.0 / inv_scale
        sigma_s = sigma * inv_scale
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            prior_mean = np.where(known, (self._prior_mean - center) * inv_scale, 0.0)
            precision = np.where(known, np.minimum((scale / self._prior_std) ** 2, 1e300), 0.0)
        if self._prior is not None and sigma_s * sigma_s > 0.0:
            cap = s.budget / s.n_candidates / (sigma_s * sigma_s)
            precision = np.minimum(precision, cap)
        return center, inv_scale, prior_mean, precision, sigma_s

    def _index_inputs(
        self,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, np.ndarray, np.ndarray, float]:
        """The arguments every compiled index rule (MOSS, Ada-UCB, the knowledge
        gradient) begins with: the statistics' ``mean, count, pending`` and
        :meth:`_scaled` at the generation's noise scale."""
        s = self._stats
        return (s.mean, s.count, s.pending, *self._scaled(s.shared_std()))

    def _units(self, sigma: float) -> tuple[float, float]:
        """``(center, inv_scale)``: ``(0, 1)`` while returns and priors are within
        ``WIDE`` and the noise ``sigma`` is not below ``1 / WIDE``; otherwise the
        middle of the candidates' means (and prior means) and one over the larger of
        their half-range and ``sigma``."""
        s = self._stats
        if not (s.extreme or self._prior_extreme or 0.0 < sigma < 1.0 / WIDE):
            return 0.0, 1.0
        values = np.concatenate([s.mean[s.count > 0], self._prior_mean[self._prior_known]])
        low, high = (float(values.min()), float(values.max())) if values.size else (0.0, 0.0)
        scale = max(min(sigma, sys.float_info.max), 0.5 * high - 0.5 * low)
        if scale == 0.0:  # no spread yet: standardize by the magnitude
            scale = max(abs(low), abs(high))
        if not 0.0 < scale < math.inf:
            return 0.0, 1.0  # nothing but zeros
        # A subnormal scale's reciprocal overflows to inf (and sigma * inf is NaN):
        # standardize by the smallest normal float instead, which keeps every
        # standardized value finite and the order of the means unchanged.
        scale = max(scale, sys.float_info.min)
        return 0.5 * low + 0.5 * high, 1.0 / scale

    def _posterior(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """The plain-numpy posterior the index rules' references share.

        Returns:
            ``sigma``, the generation's noise scale (``RunningStats.shared_std``);
            ``n``, (K,) effective counts (prior pseudo-episodes of noise std ``sigma``,
            episodes and pending picks; 0 where ineligible); ``mu``, (K,) the means
            shrunk toward the prior (NaN where neither exists); and ``eligible``, (K,)
            bool, candidates with a return or a prior.
        """
        s = self.stats
        sigma = s.shared_std()
        s2 = sigma * sigma  # (inf rather than OverflowError for extreme returns)
        n0 = self._precision(s2) * s2
        with np.errstate(divide="ignore", invalid="ignore"):
            mu = (n0 * self._prior_mean + s.count * s.mean) / (n0 + s.count)
        eligible = (s.count > 0) | (n0 > 0)
        return sigma, np.where(eligible, n0 + s.count + s.pending, 0.0), mu, eligible


@numba.njit(cache=True, inline="always")
def usual_pick(stats: Any, warm: np.ndarray, cursor: np.ndarray, prior: PriorRecord) -> Any:
    """The compiled prelude of the prior-aware rules: ``(pick, sigma, precision)``.

    ``pick`` is the warm-up's candidate, :data:`~evalloc.allocators.compiled_rule.
    ASK_SHARED_STD`, :data:`~evalloc.allocators.compiled_rule.FALLBACK` (returns or
    priors outside the usual range, where the Python rules standardize them:
    :meth:`PriorAwareAllocator._scaled`), or :data:`~evalloc.allocators.base.
    AFTER_WARM_UP`: then the rule decides with the noise scale ``sigma`` and the prior
    precisions capped as :meth:`PriorAwareAllocator._precision` caps them.
    """
    i = compiled_rule.warm_up_pick(stats, warm, cursor)
    if i != AFTER_WARM_UP:
        return i, 0.0, prior.precision
    sigma = compiled_rule.shared_std(stats)
    if sigma < 0.0:
        return compiled_rule.ASK_SHARED_STD, 0.0, prior.precision
    if stats.counters[EXTREME] != 0 or prior.extreme or 0.0 < sigma < 1.0 / WIDE:
        return compiled_rule.FALLBACK, 0.0, prior.precision
    noise_var = sigma * sigma
    if not prior.given or noise_var <= 0.0:
        return AFTER_WARM_UP, sigma, prior.precision
    cap = stats.budget / stats.counts.shape[0] / noise_var
    for j in range(prior.precision.shape[0]):
        prior.capped[j] = min(prior.precision[j], cap)
    return AFTER_WARM_UP, sigma, prior.capped
