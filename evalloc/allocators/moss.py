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


class RankedCounts(NamedTuple):
    """The effective counts behind Ada-UCB's ``H_i``, kept in ascending order between
    picks (:func:`ranked_counts`, :func:`set_count`, :func:`refresh_ranks`).

    A pick changes one or two effective counts (the candidate just observed or picked),
    so instead of sorting all K every pick (:func:`ada_ranks`) the changed ones move to
    their place by insertion and the prefix sums are recomputed from the first rank
    that moved. The arrays are the same numbers :func:`ada_ranks` builds from scratch,
    bit for bit: the sorted order of a multiset is unique and the sums are taken in the
    same order (tests/allocators/test_index_kernels.py)."""

    n: np.ndarray  # (K,) float64: each candidate's effective count at the last pick
    ranked: np.ndarray  # (K,) float64: n in ascending order
    root_prefix: np.ndarray  # (K + 1,) float64: [r] = sum of sqrt(ranked[:r]), left to right
    stale: np.ndarray  # (3,) int64: [first rank of root_prefix out of date (K: none,
    #   -1: ranked must be re-sorted), counts moved since the last refresh, 1 once a
    #   count went down (or NaN) this generation, else 0]


class AdaBonuses(NamedTuple):
    """Ada-UCB's bonus per unit sigma, ``b_i = sqrt(c log+(e / H_i) / n_i)``, kept
    between picks with the bounds that spare a new one (:func:`ada_bonuses`): a pick
    changes one or two effective counts, so most ``b_i`` are as they were.

    - ``ranks`` keeps the effective counts sorted (:class:`RankedCounts`);
    - ``bonus[i]`` is ``b_i`` as computed at rank ``rank[i]`` (the number of smaller
      counts). ``H_i = n_i (K - r) + sqrt(n_i) root_prefix[r]`` is the same float as
      long as ``n_i`` is and no rank up to ``r`` moved, so ``b_i`` is recomputed only
      when ``n_i`` changed or a count at or below its rank did (:func:`open_bonuses`),
      bit for bit the float a computation from scratch gives;
    - two upper bounds on ``b_i`` (:func:`bonus_ceiling`) spare most of the others a
      new one. ``H_i >= n_i`` (the ``j = i`` term), so MOSS's bonus with ``H = n_i``,
      which depends on ``n_i`` alone, is one (``width``, times ``1 + 1e-9``, above any
      rounding of the log). And while no effective count went down this generation
      (none does without a prior: a pick moves one from pending to observed), every
      ``H_i`` only grew and every ``n_i`` too, so the last ``b_i`` computed, widened
      past the rounding of ``H_i``'s sum and of the log (``cap``), is another.

    Ada-UCB's index and Thompson sampling's clip read them (:func:`ada_bonus`)."""

    ranks: RankedCounts  # the effective counts, sorted
    width: np.ndarray  # (K,) float64: MOSS's bonus per unit sigma with H_i = n_i, a bound
    bonus: np.ndarray  # (K,) float64: the bonus per unit sigma at H_i, as last computed
    rank: np.ndarray  # (K,) int64: the rank H_i was computed at (K: bonus out of date)
    cap: np.ndarray  # (K,) float64: that bonus widened past rounding (inf: none yet)


class MOSSState(NamedTuple):
    """The per-generation record of :class:`MOSS`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (m,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    prior: PriorRecord  # the generation's prior (zeros without one)
    c: float  # the exploration constant
    n: np.ndarray  # (K,) float64: each candidate's effective count at the last pick
    width: np.ndarray  # (K,) float64: the bonus per unit sigma at that count (Eq. 9.1)


class AdaUCBState(NamedTuple):
    """The per-generation record of :class:`AdaUCB`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (m,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    prior: PriorRecord  # the generation's prior (zeros without one)
    c: float  # the exploration constant
    kept: AdaBonuses  # the bonuses kept between picks
    mu: np.ndarray  # (K,) float64: scratch, posterior means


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
        k = s.n_candidates
        self._state = MOSSState(
            s.record, self._warm, self._cursor, self._prior_record, self.c, np.zeros(k), np.zeros(k)
        )

    def _record(self) -> MOSSState | AdaUCBState:
        return self._state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        horizon = float(self._stats.budget)
        state = self._state
        return int(_moss_argmax(*self._index_inputs(), self.c, horizon, state.n, state.width))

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
    last_n: np.ndarray,
    width: np.ndarray,
) -> int:
    """argmax of Eq. 9.1 over candidates with a return or a prior; means enter as
    ``(mean - center) * inv_scale`` (exact for 0 and 1), in the units of the priors
    and ``sigma``.

    The bonus per unit sigma depends on the effective count alone, which changes for
    one or two candidates per pick: ``width[i]`` keeps it for the count ``last_n[i]``
    and is recomputed (a log and a square root) only when that count changed. The
    index is the same float :func:`ucb_index` gives."""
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
        if n != last_n[i]:
            last_n[i] = n
            width[i] = bonus_width(c, horizon, k * n, n)
        index = mu + sigma * width[i]  # Eq. (9.1), ucb_index(mu, sigma, c, horizon, k n, n)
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
        s = self._stats
        k = s.n_candidates
        self._ada_state = AdaUCBState(
            s.record,
            self._warm,
            self._cursor,
            self._prior_record,
            self.c,
            ada_bonuses(k),
            np.empty(k),
        )

    def _record(self) -> AdaUCBState:
        return self._ada_state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        budget = float(self._stats.budget)
        state = self._ada_state
        inputs = self._index_inputs()
        return int(_ada_argmax(*inputs, self.c, budget, *state[5:]))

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
    kept: AdaBonuses,
    mu: np.ndarray,
) -> int:
    """argmax of the Ada-UCB index ``mu_i + sigma b_i`` (ties: the lowest index), with
    the bonuses ``b_i`` kept in ``kept`` (:class:`AdaBonuses`). Means enter as ``(mean
    - center) * inv_scale``, as in :func:`_moss_argmax`.

    The candidates whose bonus is kept go first: their indices set the bar that the
    others' bounds (:func:`bonus_ceiling`) must pass before their bonus is recomputed.
    The pick is the plain scan's in index order (tests/allocators/test_index_kernels.py).
    """
    k = mean.shape[0]
    s2 = sigma * sigma
    plain = center == 0.0 and inv_scale == 1.0
    eligible = False
    last_n, width, rank, bonus, cap = kept.ranks.n, kept.width, kept.rank, kept.bonus, kept.cap
    for i in range(k):
        n0 = prior_precision[i] * s2
        ni = n0 + count[i] + pending[i] if (count[i] > 0 or n0 > 0.0) else 0.0
        if ni != last_n[i]:
            note_count(kept, i, ni, c, horizon)
        if ni > 0.0:  # (a NaN count's index is NaN, never picked)
            m = standardized(mean[i], count[i], center, inv_scale, plain)
            mu[i] = shrunk_mean(n0, prior_mean[i], count[i], m)
            eligible = True
    if not eligible:
        return -1
    ranked, root_prefix = open_bonuses(kept)
    grew = kept.ranks.stale[2] == 0
    best = -1
    best_index = -np.inf
    for i in range(k):
        if rank[i] < k and last_n[i] > 0.0:
            index = mu[i] + sigma * bonus[i]  # ucb_index(mu, sigma, c, horizon, H_i, n_i)
            if index > best_index:
                best = i
                best_index = index
    for i in range(k):
        if rank[i] < k or not last_n[i] > 0.0:
            continue
        bound = mu[i] + sigma * bonus_ceiling(width[i], cap[i], grew)
        if not (bound > best_index or (bound == best_index and i < best)):
            continue  # (a NaN bound: the index is NaN too)
        index = mu[i] + sigma * ada_bonus(kept, i, c, horizon, ranked, root_prefix)
        if index > best_index or (index == best_index and i < best):
            best = i
            best_index = index
    return best


def ada_bonuses(k: int) -> AdaBonuses:
    """An :class:`AdaBonuses` for K candidates with no effective count yet."""
    return AdaBonuses(ranked_counts(k), np.zeros(k), np.zeros(k), np.full(k, k), np.full(k, np.inf))


@numba.njit(cache=True)
def note_count(kept: AdaBonuses, i: int, ni: float, c: float, horizon: float) -> None:
    """Candidate i's effective count at this pick is ``ni`` (0: no return, no prior),
    not the one kept (the callers test that inline: it is the rare case)."""
    if ni > 0.0:
        kept.width[i] = bonus_width(c, horizon, ni, ni) * _ABOVE_ROUNDING
    set_count(kept.ranks, i, ni)
    kept.rank[i] = kept.rank.shape[0]


@numba.njit(cache=True, inline="always")
def open_bonuses(kept: AdaBonuses) -> tuple[np.ndarray, np.ndarray]:
    """After every :func:`note_count` of a pick: the sorted counts and their root
    prefix sums brought up to date, and every bonus whose ``H_i`` may have changed
    marked out of date. Returns ``(ranked, root_prefix)`` for :func:`ada_bonus`."""
    moved = kept.ranks.stale[0]  # the first rank that moved since the last pick (-1: all)
    ranked, root_prefix = refresh_ranks(kept.ranks)
    rank = kept.rank
    k = rank.shape[0]
    for i in range(k):
        if rank[i] >= moved:
            rank[i] = k
    return ranked, root_prefix


@numba.njit(cache=True, inline="always")
def bonus_ceiling(width: float, cap: float, grew: bool) -> float:
    """An upper bound, with no log, on the bonus of a candidate whose bonus is out of
    date: its ``width`` and, if every count only grew (``kept.ranks.stale[2] == 0``),
    its ``cap``."""
    return min(width, cap) if grew else width


@numba.njit(cache=True, inline="always")
def ada_bonus(
    kept: AdaBonuses,
    i: int,
    c: float,
    horizon: float,
    ranked: np.ndarray,
    root_prefix: np.ndarray,
) -> float:
    """Candidate i's bonus per unit sigma, ``bonus_width(c, horizon, H_i, n_i)`` (kept,
    or computed and kept), after :func:`open_bonuses`."""
    k = kept.rank.shape[0]
    if kept.rank[i] < k:
        return kept.bonus[i]
    ni = kept.ranks.n[i]
    r = np.searchsorted(ranked, ni)  # first rank with n_j >= n_i
    b = bonus_width(c, horizon, ada_confidence_at(ni, r, ranked, root_prefix), ni)
    kept.bonus[i] = b
    kept.rank[i] = r
    # H_i's sum of K + 4 rounded terms is within (2 K + 8) 2^-53 of the exact one
    # (relatively), which moves the log by as much: 1e-12 (K + 1) covers it.
    kept.cap[i] = b * _ABOVE_ROUNDING + math.sqrt(c * 1e-12 * (k + 1) / ni)
    return b


_ABOVE_ROUNDING = 1.0 + 1e-9  # widens a bound past the log's rounding (below 1e-15)


@numba.njit(cache=True, inline="always")
def bonus_width(c: float, horizon: float, h: float, n: float) -> float:
    """The bonus per unit sigma, ``sqrt(c max(0, log(e / H)) / n)``."""
    return math.sqrt(c * max(0.0, math.log(horizon / h)) / n)


@numba.njit(cache=True, inline="always")
def ucb_index(mu: float, sigma: float, c: float, horizon: float, h: float, n: float) -> float:
    """The horizon-aware index ``mu + sigma sqrt(c max(0, log(e / H)) / n)`` that MOSS
    (``H = K n``, Eq. 9.1), Ada-UCB (``H = H_i``) and Thompson sampling's clip share."""
    return mu + sigma * bonus_width(c, horizon, h, n)


def ranked_counts(k: int) -> RankedCounts:
    """A :class:`RankedCounts` for K candidates with no effective count yet (all 0)."""
    return RankedCounts(np.zeros(k), np.zeros(k), np.zeros(k + 1), np.array([k, 0, 0]))


_MOVES_BEFORE_SORTING = 8  # more changed counts than this in one pick: sort them all


@numba.njit(cache=True)
def set_count(ranks: RankedCounts, i: int, new: float) -> None:
    """Make ``new`` candidate i's effective count, moving it to its rank: O(the ranks
    it passes). Many changes at once (a prior's pseudo-episodes change with sigma) or a
    NaN leave the order to be sorted afresh by :func:`refresh_ranks`."""
    n, ranked, stale = ranks.n, ranks.ranked, ranks.stale
    old = n[i]
    n[i] = new
    if not new >= old:
        stale[2] = 1
    if stale[0] < 0:
        return
    stale[1] += 1
    k = ranked.shape[0]
    if stale[1] > _MOVES_BEFORE_SORTING or math.isnan(old) or math.isnan(new):
        stale[0] = -1
        return
    # the last copy of old (moving up) or the first (moving down): passes no equal value
    lo, hi = 0, k
    while lo < hi:
        mid = (lo + hi) // 2
        if ranked[mid] < old or (new > old and ranked[mid] == old):
            lo = mid + 1
        else:
            hi = mid
    p = lo - 1 if new > old else lo
    if not (0 <= p < k and ranked[p] == old):  # cannot happen; sort afresh if it does
        stale[0] = -1
        return
    if new > old:
        first = p
        while p + 1 < k and ranked[p + 1] < new:
            ranked[p] = ranked[p + 1]
            p += 1
    else:
        while p > 0 and ranked[p - 1] > new:
            ranked[p] = ranked[p - 1]
            p -= 1
        first = p
    ranked[p] = new
    stale[0] = min(stale[0], first)


@numba.njit(cache=True)
def refresh_ranks(ranks: RankedCounts) -> tuple[np.ndarray, np.ndarray]:
    """``(ranked, root_prefix)`` brought up to date: what :func:`ada_ranks` returns for
    ``ranks.n``, recomputing the sums only from the first rank that moved
    (``ranks.stale[0]`` before the call; -1: re-sorted)."""
    ranked, root_prefix, stale = ranks.ranked, ranks.root_prefix, ranks.stale
    k = ranked.shape[0]
    first = stale[0]
    if first < 0:
        ranked[:] = np.sort(ranks.n)
        first = 0
    for r in range(first, k):
        root_prefix[r + 1] = root_prefix[r] + math.sqrt(ranked[r])
    # NaN counts (np.sort puts them last) leave the order to be re-sorted next time
    stale[0] = -1 if k > 0 and math.isnan(ranked[k - 1]) else k
    stale[1] = 0
    return ranked, root_prefix


@numba.njit(cache=True)
def ada_ranks(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The effective counts sorted, and the prefix sums of their square roots, from
    scratch in O(K log K): what :func:`ada_confidence` reads (:class:`RankedCounts`
    keeps them up to date instead)."""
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
    return ada_confidence_at(ni, r, ranked, root_prefix)


@numba.njit(cache=True, inline="always")
def ada_confidence_at(ni: float, r: int, ranked: np.ndarray, root_prefix: np.ndarray) -> float:
    """:func:`ada_confidence` for a count ``ni`` of rank ``r`` (``r`` counts below it)."""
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
                        sigma, state.c, horizon, state.n, state.width)  # fmt: skip


@numba.njit(cache=True)
def _ada_choose(state: AdaUCBState, rng: np.random.Generator) -> int:
    s = state.stats
    i, sigma, precision = usual_pick(s, state.warm, state.cursor, state.prior)
    if i != AFTER_WARM_UP:
        return i
    horizon = float(s.budget)
    return _ada_argmax(s.mean, s.counts, s.pending, 0.0, 1.0, state.prior.mean, precision,
                       sigma, state.c, horizon, state.kept, state.mu)  # fmt: skip


@numba.njit(cache=True)
def _observe_compiled(state: MOSSState | AdaUCBState, i: int, x: float) -> None:
    pass  # the statistics are all the rule reads


compiled_rule.register(MOSSState, _moss_choose, _observe_compiled)
compiled_rule.register(AdaUCBState, _ada_choose, _observe_compiled)
