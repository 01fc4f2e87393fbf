"""The online knowledge gradient: one-step look-ahead for cumulative reward.

Ryzhov, Powell and Frazier, "The knowledge gradient algorithm for a general class of
online learning problems", Operations Research 60(1):180-195, 2012. With Gaussian
beliefs ``N(mu_i, s_i^2)`` about each arm's mean and a finite horizon, the online KG
policy plays

    argmax_i  mu_i + H * nu_i                                   (online KG decision)

where H is the number of decisions left after this one and nu_i the off-line
knowledge-gradient value of one more measurement of arm i (Frazier, Powell and Dayanik
2008, Eq. 5 there):

    nu_i = st_i * f(-|mu_i - max_{j != i} mu_j| / st_i),   f(z) = z Phi(z) + phi(z)

``st_i^2 = s_i^2 - s_i'^2`` the reduction of the posterior variance one measurement
brings. The horizon comes from the known per-generation budget, so exploration is worth
more early in a generation and nothing at its end.

Unknown variance. The paper assumes a known measurement noise sigma. Here sigma is the
generation's pooled within-candidate standard deviation
(``RunningStats.shared_std``, as interval estimation uses) and the belief
about arm i after n_i episodes is the non-informative posterior ``N(xbar_i,
sigma^2 / n_i)``, so ``st_i = sigma / sqrt(n_i (n_i + 1))``. Every quantity then scales
with the rewards: an affine change ``a r + b`` (a > 0) leaves the choices unchanged.
A :class:`~evalloc.allocators.base.Prior` adds ``sigma^2 / prior_std^2`` pseudo-episodes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import AFTER_WARM_UP, N_PENDING, SPENT, Prior, StatsRecord
from evalloc.allocators.prior_aware import (
    PriorAwareAllocator,
    PriorRecord,
    shrunk_mean,
    standardized,
    usual_pick,
)

_SQRT2 = math.sqrt(2.0)
_INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)
_ABOVE_ROUNDING = 1.0 + 1e-6


class KnowledgeGradientState(NamedTuple):
    """The per-generation record of :class:`KnowledgeGradient`."""

    stats: StatsRecord  # the generation's statistics
    warm: np.ndarray  # (m,) int64: the warm-up order
    cursor: np.ndarray  # (1,) int64: position in warm
    prior: PriorRecord  # the generation's prior (zeros without one)
    mu: np.ndarray  # (K,) float64: scratch, posterior means
    n: np.ndarray  # (K,) float64: scratch, effective counts


class KnowledgeGradient(PriorAwareAllocator):
    """Online knowledge gradient (Ryzhov, Powell and Frazier 2012) with the pooled std.

    Every candidate (or every one a prior does not rule out) is evaluated once first,
    in index order; then each episode goes to ``argmax mu_i + H nu_i`` with
    ``H = budget - spent - pending - 1``. Ties go to the lowest index. No parameter.

    Pending picks: counted in ``n_i`` for ``st_i`` (as if observed, the mean unchanged),
    and in the horizon, so a batch spreads over the candidates whose next episode is
    worth most.

    Args:
        skip_z: prior interval width for skipping first episodes; ``None`` never skips.
    """

    name = "kg"
    state_type = KnowledgeGradientState

    def __init__(self, skip_z: float | None = 2.0) -> None:
        super().__init__(skip_z=skip_z)

    def _on_start(self, prior: Prior | None) -> None:
        super()._on_start(prior)
        k = self._stats.n_candidates
        self._mu = np.empty(k)  # scratch for the kernel
        self._n = np.empty(k)
        self._state = KnowledgeGradientState(
            self._stats.record, self._warm, self._cursor, self._prior_record, self._mu, self._n
        )

    def _record(self) -> KnowledgeGradientState:
        return self._state

    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        s = self._stats
        horizon = float(max(s.budget - s.spent - s.n_pending - 1, 0))
        return int(_kg_argmax(*self._index_inputs(), horizon, self._mu, self._n))

    def indices(self) -> np.ndarray:
        """``mu_i + H nu_i`` in plain numpy (scipy's normal), the readable reference.

        Returns:
            (K,) float64; -inf for candidates with neither a return nor a prior.
        """
        # Imported here: only this reference uses scipy's normal, and scipy.stats is
        # slow to import (about 0.6 s) for a user who only runs the allocator.
        from scipy.stats import norm

        s = self.stats
        sigma, n, mu, eligible = self._posterior()
        with np.errstate(divide="ignore", invalid="ignore"):
            st = sigma / np.sqrt(n * (n + 1.0))
        mu = np.where(eligible, mu, -np.inf)
        order = np.argsort(-mu, kind="stable")
        best_other = np.full(s.n_candidates, mu[order[0]])
        best_other[order[0]] = mu[order[1]] if s.n_candidates > 1 else -np.inf
        with np.errstate(divide="ignore", invalid="ignore"):
            z = -np.abs(mu - best_other) / st
            nu = np.where(st > 0, st * (z * norm.cdf(z) + norm.pdf(z)), 0.0)
        horizon = max(s.budget - s.spent - s.n_pending - 1, 0)
        nu = np.where(np.isfinite(nu), nu, 0.0)
        return np.where(eligible, mu + horizon * nu, -np.inf)

    def __repr__(self) -> str:
        return f"KnowledgeGradient(skip_z={self.skip_z})"


@numba.njit(cache=True, inline="always")
def kg_f(z: float) -> float:
    """``f(z) = z Phi(z) + phi(z)`` for ``z <= 0``, without cancellation in the tail.

    For ``z < -15`` the difference of two nearly equal terms is replaced by the
    asymptotic series of ``1 - x R(x)`` (R the Mills ratio, Abramowitz and Stegun
    26.2.12): ``f(-x) = phi(x) (1/x^2 - 3/x^4 + 15/x^6 - 105/x^8 + 945/x^10)``,
    relative error below 1e-9 there; above it the direct form loses under 3 digits.
    """
    x = -z
    return kg_f_at(x, _INV_SQRT2PI * math.exp(-0.5 * x * x))


@numba.njit(cache=True, inline="always")
def kg_f_at(x: float, phi: float) -> float:
    """:func:`kg_f` at ``z = -x`` given ``phi = phi(x)``, computed as :func:`kg_f` does."""
    if x < 15.0:
        return phi - x * 0.5 * math.erfc(x / _SQRT2)
    r = 1.0 / (x * x)
    return phi * r * (1.0 - r * (3.0 - r * (15.0 - r * (105.0 - 945.0 * r))))


@numba.njit(cache=True)
def kg_value(mu: float, best_other: float, st: float) -> float:
    """The off-line KG value ``st f(-|mu - best_other| / st)``; 0 when ``st == 0``."""
    if st <= 0.0:
        return 0.0
    return st * kg_f(-abs(mu - best_other) / st)


@numba.njit(cache=True)
def kg_argmax_gaussian(mu: np.ndarray, st: np.ndarray, eligible: np.ndarray, horizon: float) -> int:
    """argmax over eligible i of ``mu_i + horizon * kg_value`` (ties: lowest index)."""
    k = mu.shape[0]
    first = -np.inf
    second = -np.inf
    arg_first = -1
    for i in range(k):
        if eligible[i]:
            m = mu[i]
            if m > first:
                second = first
                first = m
                arg_first = i
            elif m > second:
                second = m
    best = -1
    best_index = -np.inf
    for i in range(k):
        if not eligible[i]:
            continue
        other = second if i == arg_first else first
        index = mu[i] + horizon * kg_value(mu[i], other, st[i])
        if index > best_index:
            best = i
            best_index = index
    return best


@numba.njit(cache=True)
def _kg_argmax(
    mean: np.ndarray,
    count: np.ndarray,
    pending: np.ndarray,
    center: float,
    inv_scale: float,
    prior_mean: np.ndarray,
    prior_precision: np.ndarray,
    sigma: float,
    horizon: float,
    mu: np.ndarray,
    n: np.ndarray,
) -> int:
    """Posterior means and effective counts into ``mu``/``n``, then the online KG rule.
    Means enter as ``(mean - center) * inv_scale`` (exact for 0 and 1), in the units
    of the priors and ``sigma``."""
    k = mean.shape[0]
    plain = center == 0.0 and inv_scale == 1.0
    s2 = sigma * sigma
    first = -np.inf
    second = -np.inf
    arg_first = -1
    for i in range(k):
        n_obs = count[i]
        n0 = prior_precision[i] * s2
        if n_obs == 0 and n0 <= 0.0:
            n[i] = -1.0  # not eligible
            continue
        x = standardized(mean[i], n_obs, center, inv_scale, plain)
        m = shrunk_mean(n0, prior_mean[i], n_obs, x)
        mu[i] = m
        n[i] = n0 + n_obs + pending[i]
        if m > first:
            second = first
            first = m
            arg_first = i
        elif m > second:
            second = m
    # The pick is the first candidate with the largest index (the lowest on ties). The
    # KG value never exceeds st phi(0), in floats too (f(z) <= f(0) = phi(0) for z <= 0,
    # exp of a negative is at most 1, and rounding is monotone), so mu + horizon
    # (st phi(0)), formed in the same operations, bounds the computed index from above:
    # a candidate whose bound does not beat the best so far cannot be picked, and its
    # exp and erfc are skipped. The candidate with the largest mean goes first, since it
    # usually has the best index; then the others in order. The pick is the one the
    # plain scan in index order makes (tests/allocators/test_knowledge_gradient.py).
    # A second bound, with the distance to the best other mean, spares most of the rest.
    best = -1
    best_index = -np.inf
    for t in range(-1, k):
        i = arg_first if t < 0 else t
        if i < 0 or (t >= 0 and i == arg_first):
            continue
        ni = n[i]
        if ni < 0.0:
            continue
        st = sigma / math.sqrt(ni * (ni + 1.0))
        m = mu[i]
        other = second if i == arg_first else first
        if st > 0.0:
            bound = m + horizon * (st * _INV_SQRT2PI)
            if not (bound > best_index or (bound == best_index and i < best)):
                continue
            # A tighter bound, still without exp or erfc: f(-x) <= phi(x) / (1 + x^2)
            # <= phi(0) / (1 + x^2) for x >= 0 (Mills' ratio, 1 - Phi(x) >= x phi(x) /
            # (1 + x^2); Gordon 1941), widened by 1e-6 past kg_f's rounding (below
            # 1e-13 relative, the cancellation of its two terms for x < 15 included).
            x = abs(m - other) / st
            bound = m + horizon * (st * (_INV_SQRT2PI * _ABOVE_ROUNDING / (1.0 + x * x)))
            if not (bound > best_index or (bound == best_index and i < best)):
                continue
            phi = _INV_SQRT2PI * math.exp(-0.5 * x * x)  # and with phi(x) itself
            bound = m + horizon * (st * (phi * _ABOVE_ROUNDING / (1.0 + x * x)))
            if not (bound > best_index or (bound == best_index and i < best)):
                continue
            # kg_value(m, other, st), the same operations (x is kg_f's -z, bit for bit)
            index = m + horizon * (st * kg_f_at(x, phi))  # online KG decision
        else:
            index = m + horizon * kg_value(m, other, st)
        if index > best_index or (index == best_index and i < best):
            best = i
            best_index = index
    return best


@numba.njit(cache=True)
def _choose_compiled(state: KnowledgeGradientState, rng: np.random.Generator) -> int:
    s = state.stats
    i, sigma, precision = usual_pick(s, state.warm, state.cursor, state.prior)
    if i != AFTER_WARM_UP:
        return i
    horizon = float(max(s.budget - s.counters[SPENT] - s.counters[N_PENDING] - 1, 0))
    return _kg_argmax(s.mean, s.counts, s.pending, 0.0, 1.0, state.prior.mean, precision, sigma,
                      horizon, state.mu, state.n)  # fmt: skip


@numba.njit(cache=True)
def _observe_compiled(state: KnowledgeGradientState, i: int, x: float) -> None:
    pass  # the statistics are all the rule reads


compiled_rule.register(KnowledgeGradientState, _choose_compiled, _observe_compiled)
