"""MOSS, scaled by the observed spread: a horizon-aware index that needs no tuning to
the reward scale.

MOSS ("Minimax Optimal Strategy in the Stochastic case"; Audibert and Bubeck,
"Minimax policies for adversarial and stochastic bandits", COLT 2009; in the form of
Lattimore and Szepesvari, *Bandit Algorithms*, 2020, Algorithm 8 / Eq. 9.1) plays the
arm with the highest

    mean_i + sigma * sqrt(c * max(0, log(e / (K n_i))) / n_i)                 (Eq. 9.1)

where e is the horizon (here the generation's known budget), K the number of arms,
n_i the episodes of arm i and sigma the noise scale. The theory is for 1-subgaussian
rewards with c = 4; here sigma is the generation's pooled within-candidate standard
deviation (``RunningStats.shared_std``, the same as interval estimation
uses), so an affine change of the rewards ``a r + b`` (a > 0) scales every index by
``a`` and shifts it by ``b``, and the choices do not change. Nothing is tuned to a
domain's reward scale. Once an arm has ``e / K`` episodes its bonus is zero: MOSS
explores only as much as the horizon can repay.

:class:`AdaUCB` refines the confidence level with the other arms' counts (Lattimore,
"Refining the confidence level for optimistic bandit strategies", JMLR 19, 2018,
Ada-UCB): ``log(e / (K n_i))`` becomes ``log(e / H_i)`` with
``H_i = sum_j min(n_i, sqrt(n_i n_j))``. With equal counts the two agree; once the
generation concentrates on a few candidates (the usual case: the best of 100 takes
most of 10,000 episodes) the contenders keep a small bonus where MOSS's has vanished,
so they are told apart instead of being settled by a coin flip.
"""

from __future__ import annotations

import math
from typing import ClassVar, NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import AFTER_WARM_UP, Prior, StatsRecord
from evalloc.allocators.prior_aware import (
    PriorAwareAllocator,
    PriorRecord,
    shrunk_mean,
    standardized,
    usual_pick,
)
from evalloc.core import checks


class MOSSState(NamedTuple):
    """The per-generation record of :class:`MOSS`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (m,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    prior: PriorRecord  # the generation's prior (zeros without one)
    c: float  # the exploration constant


class AdaUCBState(NamedTuple):
    """The per-generation record of :class:`AdaUCB`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (m,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    prior: PriorRecord  # the generation's prior (zeros without one)
    c: float  # the exploration constant
    n: np.ndarray  # (K,) float64: scratch, effective counts


class MOSS(PriorAwareAllocator):
    """Sigma-scaled MOSS index (Eq. 9.1) with the generation's budget as horizon.

    Every candidate (all of them, or those a prior does not rule out; see
    :class:`~evalloc.allocators.prior_aware.PriorAwareAllocator`) is evaluated once first, in index
    order. Then each episode goes to the highest index; ties to the lowest index.

    A prior enters as pseudo-episodes (``sigma^2 / prior_std^2`` of them at the prior
    mean), so ``mean_i`` is the posterior mean and ``n_i`` the effective count.

    Pending picks: counted in ``n_i`` (the bonus shrinks as if they had been observed,
    the mean unchanged), so a batch spreads over the most promising candidates.

    Args:
        c: exploration constant, > 0. The theory's is 4 (for 1-subgaussian rewards);
            the default 0.25 was chosen once on simulations (seeds 0-59 of the three
            bandit families) and is used unchanged for every family and domain.
        skip_z: prior interval width for skipping first episodes; ``None`` never skips.
    """

    name = "moss"
    state_type: ClassVar[type | None] = MOSSState

    def __init__(self, c: float = 0.25, skip_z: float | None = 2.0) -> None:
        super().__init__(skip_z=skip_z)
        self.c = checks.real(c, "c", low=0.0, low_open=True, why="MOSS's exploration constant")

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        s = self._stats
        self._state = MOSSState(s.record, self._warm, self._cursor, self._prior_record, self.c)

    def _record(self) -> MOSSState | AdaUCBState:
        return self._state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        return int(_moss_argmax(*self._index_inputs(), self.c, float(self._stats.budget)))

    def indices(self) -> np.ndarray:
        """The index of Eq. 9.1 in plain numpy, the readable reference for the kernel.

        Returns:
            (K,) float64; -inf for candidates with neither a return nor a prior.
        """
        s = self.stats
        sigma, n, mu, eligible = self._posterior()
        with np.errstate(divide="ignore", invalid="ignore"):
            bonus = sigma * np.sqrt(
                self.c * np.maximum(0.0, np.log(s.budget / (s.n_candidates * n))) / n
            )  # Eq. (9.1)
        return np.where(eligible, mu + bonus, -np.inf)

    def __repr__(self) -> str:
        return f"MOSS(c={self.c}, skip_z={self.skip_z})"


@numba.njit(cache=True)
def _moss_argmax(
    mean: np.ndarray,
    count: np.ndarray,
    pending: np.ndarray,
    center: float,
    inv_scale: float,
    prior_mean: np.ndarray,
    prior_precision: np.ndarray,
    sigma: float,
    c: float,
    horizon: float,
) -> int:
    """argmax of Eq. 9.1 over candidates with a return or a prior; means enter as
    ``(mean - center) * inv_scale`` (exact for 0 and 1), in the units of the priors
    and ``sigma``."""
    k = mean.shape[0]
    s2 = sigma * sigma
    plain = center == 0.0 and inv_scale == 1.0
    best = -1
    best_index = -np.inf
    for i in range(k):
        n_obs = count[i]
        n0 = prior_precision[i] * s2
        if n_obs == 0 and n0 <= 0.0:
            continue
        m = standardized(mean[i], n_obs, center, inv_scale, plain)
        mu = shrunk_mean(n0, prior_mean[i], n_obs, m)
        n = n0 + n_obs + pending[i]
        index = ucb_index(mu, sigma, c, horizon, k * n, n)  # Eq. (9.1)
        if index > best_index:
            best = i
            best_index = index
    return best


class AdaUCB(MOSS):
    """Sigma-scaled Ada-UCB (Lattimore 2018): MOSS with ``H_i`` for ``K n_i``.

    Index ``mean_i + sigma * sqrt(c * max(0, log(e / H_i)) / n_i)``,
    ``H_i = sum_j min(n_i, sqrt(n_i n_j))`` over candidates with a return or a prior
    (effective counts: episodes, pending picks and prior pseudo-episodes). Everything
    else (warm-up, priors, pending picks, scale-freeness) is as in :class:`MOSS`.

    Args:
        c: exploration constant, > 0 (default 0.3, chosen once on simulations,
            seeds 0-59 of the three bandit families, and used unchanged everywhere;
            at one episode each of 100 candidates with 10,000 episodes the bonus is
            then 1.18 sigma, close to interval estimation's 1.28 at alpha = 20).
        skip_z: prior interval width for skipping first episodes; ``None`` never skips.
    """

    name = "ada-ucb"
    state_type: ClassVar[type | None] = AdaUCBState

    def __init__(self, c: float = 0.3, skip_z: float | None = 2.0) -> None:
        super().__init__(c=c, skip_z=skip_z)

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        self._n = np.empty(self._stats.n_candidates)  # scratch for the kernel
        s = self._stats
        self._ada_state = AdaUCBState(
            s.record, self._warm, self._cursor, self._prior_record, self.c, self._n
        )

    def _record(self) -> AdaUCBState:
        return self._ada_state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        budget = float(self._stats.budget)
        return int(_ada_argmax(*self._index_inputs(), self.c, budget, self._n))

    def indices(self) -> np.ndarray:
        """The Ada-UCB index in plain numpy (O(K^2)), the readable reference.

        Returns:
            (K,) float64; -inf for candidates with neither a return nor a prior.
        """
        s = self.stats
        sigma, n, mu, eligible = self._posterior()
        h = ada_confidence_reference(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            bonus = sigma * np.sqrt(self.c * np.maximum(0.0, np.log(s.budget / h)) / n)
        return np.where(eligible, mu + bonus, -np.inf)

    def __repr__(self) -> str:
        return f"AdaUCB(c={self.c}, skip_z={self.skip_z})"


@numba.njit(cache=True)
def _ada_argmax(
    mean: np.ndarray,
    count: np.ndarray,
    pending: np.ndarray,
    center: float,
    inv_scale: float,
    prior_mean: np.ndarray,
    prior_precision: np.ndarray,
    sigma: float,
    c: float,
    horizon: float,
    n: np.ndarray,
) -> int:
    """argmax of the Ada-UCB index, ``H_i`` from :func:`ada_confidence`. Means enter
    as ``(mean - center) * inv_scale``, as in :func:`_moss_argmax`."""
    k = mean.shape[0]
    s2 = sigma * sigma
    plain = center == 0.0 and inv_scale == 1.0
    for i in range(k):
        n0 = prior_precision[i] * s2
        n[i] = n0 + count[i] + pending[i] if (count[i] > 0 or n0 > 0.0) else 0.0
    ranked, root_prefix = ada_ranks(n)
    best = -1
    best_index = -np.inf
    for i in range(k):
        ni = n[i]
        if ni <= 0.0:
            continue
        n_obs = count[i]
        n0 = prior_precision[i] * s2
        m = standardized(mean[i], n_obs, center, inv_scale, plain)
        mu = shrunk_mean(n0, prior_mean[i], n_obs, m)
        index = ucb_index(mu, sigma, c, horizon, ada_confidence(ni, ranked, root_prefix), ni)
        if index > best_index:
            best = i
            best_index = index
    return best


@numba.njit(cache=True, inline="always")
def ucb_index(mu: float, sigma: float, c: float, horizon: float, h: float, n: float) -> float:
    """The horizon-aware index ``mu + sigma sqrt(c max(0, log(e / H)) / n)`` that MOSS
    (``H = K n``, Eq. 9.1), Ada-UCB (``H = H_i``) and Thompson sampling's clip share."""
    return mu + sigma * math.sqrt(c * max(0.0, math.log(horizon / h)) / n)


@numba.njit(cache=True)
def ada_ranks(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The effective counts sorted, and the prefix sums of their square roots: what
    :func:`ada_confidence` reads, built once per pick in O(K log K)."""
    k = n.shape[0]
    ranked = np.sort(n)
    root_prefix = np.zeros(k + 1)
    for r in range(k):
        root_prefix[r + 1] = root_prefix[r] + math.sqrt(ranked[r])
    return ranked, root_prefix


@numba.njit(cache=True, inline="always")
def ada_confidence(ni: float, ranked: np.ndarray, root_prefix: np.ndarray) -> float:
    """Ada-UCB's ``H_i = sum_j min(n_i, sqrt(n_i n_j))`` (Lattimore 2018) in O(log K),
    from :func:`ada_ranks`: ``n_i #{j: n_j >= n_i} + sqrt(n_i) sum_{j: n_j < n_i}
    sqrt(n_j)``."""
    r = np.searchsorted(ranked, ni)  # first rank with n_j >= n_i
    return ni * (ranked.shape[0] - r) + math.sqrt(ni) * root_prefix[r]


def ada_confidence_reference(n: np.ndarray) -> np.ndarray:
    """(K,) ``H_i = sum_j min(n_i, sqrt(n_i n_j))`` in plain numpy, O(K^2): the
    readable reference for :func:`ada_confidence`."""
    return np.minimum(n[:, None], np.sqrt(n[:, None] * n[None, :])).sum(axis=1)


@numba.njit(cache=True)
def _moss_choose(state: MOSSState, rng: np.random.Generator) -> int:
    s = state.stats
    i, sigma, precision = usual_pick(s, state.warm, state.cursor, state.prior)
    if i != AFTER_WARM_UP:
        return i
    horizon = float(s.budget)
    return _moss_argmax(s.mean, s.counts, s.pending, 0.0, 1.0, state.prior.mean, precision,
                        sigma, state.c, horizon)  # fmt: skip


@numba.njit(cache=True)
def _ada_choose(state: AdaUCBState, rng: np.random.Generator) -> int:
    s = state.stats
    i, sigma, precision = usual_pick(s, state.warm, state.cursor, state.prior)
    if i != AFTER_WARM_UP:
        return i
    horizon = float(s.budget)
    return _ada_argmax(s.mean, s.counts, s.pending, 0.0, 1.0, state.prior.mean, precision,
                       sigma, state.c, horizon, state.n)  # fmt: skip


@numba.njit(cache=True)
def _observe_compiled(state: MOSSState | AdaUCBState, i: int, x: float) -> None:
    pass  # the statistics are all the rule reads


compiled_rule.register(MOSSState, _moss_choose, _observe_compiled)
compiled_rule.register(AdaUCBState, _ada_choose, _observe_compiled)
