"""The allocator contract and the running statistics every allocator reads.

An *evaluation allocator* decides, before every episode of a generation, which
candidate runs next (Whiteson and Stone, "On-line evolutionary computation for
reinforcement learning in stochastic domains", GECCO 2006, Section 3). The contract,
stated once here and honoured by every allocator in :data:`evalloc.allocators.ALLOCATORS`::

    alloc.start(n_candidates, budget)        # a new generation
    for _ in range(budget):
        i = alloc.select(rng)                # which candidate runs next (now pending)
        alloc.observe(i, run_episode(i))     # its return; clears the pending pick
    est = alloc.estimates()                  # means, counts, stds, standard errors

``select_batch(k, rng)`` makes ``k`` picks at once for ``k`` parallel workers; each is
*pending* until its return is observed. Pending picks count against the budget, and
each allocator says in its docstring how they enter its rule. Every ``observe`` must
answer one pending pick of that candidate.

:class:`RunningStats` keeps, per candidate, the count, mean and sum of squared
deviations (Welford 1962), updated in place in O(1) per observation; no allocator keeps
its own copy of counts.
"""

from __future__ import annotations

import functools
import inspect
import math
import operator
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar

import numba
import numpy as np

from evalloc.core import checks
from evalloc.core.records import Estimates, Prior

#: Magnitude of returns beyond which rules that square them (MOSS, KG, Thompson
#: sampling, the Kalman filter) compute on standardized returns: squares of 1e50 and
#: their sums stay far inside float64.
WIDE = 1e50


class RunningStats:
    """Count, mean and sum of squared deviations per candidate, plus the budget.

    Updated in place by :meth:`push` (Welford's algorithm: one pass, O(1), stable for
    large returns such as -10,000 per episode). Allocators read these arrays; users
    should treat them as read-only.

    Attributes:
        count: (K,) int64, episodes observed per candidate.
        mean: (K,) float64, sample mean per candidate (0 where count == 0).
        m2: (K,) float64, sum of squared deviations from the mean per candidate, times
            ``m2_scale ** 2``.
        pending: (K,) int64, picks selected but not yet observed, per candidate.
        budget: episodes this generation may use.
        spent: episodes observed so far.
        n_pending: picks in flight, ``pending.sum()``.
        n_observed: candidates with ``count >= 1``.
        m2_total: ``m2.sum()``, kept incrementally for the pooled standard deviation.
        m2_scale: 1.0, unless the squared deviations of this generation's returns
            overflow a float (returns beyond about 1e154 in magnitude): then a power
            of two below 1 that keeps ``m2`` finite, so every finite return works.
        extreme: whether a return beyond :data:`WIDE` in magnitude was observed (rules
            that would square such returns compute on standardized ones instead).

    The hot path (:meth:`answer_pick`) is one compiled call: numba-compiled code does
    the O(1) update about twice as fast as numpy scalar indexing from Python.
    """

    def __init__(self, n_candidates: int, budget: int) -> None:
        self.n_candidates = n_candidates
        self.count = np.zeros(n_candidates, dtype=np.int64)
        self.mean = np.zeros(n_candidates, dtype=np.float64)
        self.m2 = np.zeros(n_candidates, dtype=np.float64)
        self.pending = np.zeros(n_candidates, dtype=np.int64)
        self.budget = budget
        self.spent = 0
        self.n_pending = 0
        self.n_observed = 0
        # [m2.sum(), m2_scale] in one array so that the kernel updates them.
        # m2.sum() is kept incrementally: a sum of non-negative Welford increments, so
        # nothing is lost to cancellation.
        self._totals = np.array([0.0, 1.0])
        self.extreme = False

    @property
    def m2_total(self) -> float:
        """``m2.sum()``, kept incrementally for the pooled standard deviation."""
        return self._totals.item(0)

    @property
    def m2_scale(self) -> float:
        """``m2`` holds squared deviations times ``m2_scale ** 2`` (1.0 unless they
        would overflow)."""
        return self._totals.item(1)

    @property
    def remaining(self) -> int:
        """Episodes not yet spent or in flight: ``budget - spent - n_pending``."""
        return self.budget - self.spent - self.n_pending

    def push(self, i: int, x: float) -> None:
        """Add one return ``x`` of candidate ``i`` (no checks: the caller validated).

        The readable reference for :meth:`answer_pick`, which does the same update in
        compiled code and also clears a pending pick. Returns so large that the
        squares overflow take the kernel's rescaling path, which this reference skips.
        """
        c = self.count.item(i) + 1
        self.count[i] = c
        old = self.mean.item(i)
        delta = x - old
        new = old + delta / c
        self.mean[i] = new
        increment = delta * (x - new)  # Welford: m2 += (x - old mean) (x - new mean)
        self.m2[i] = self.m2.item(i) + increment
        self._totals[0] += increment
        self.extreme = self.extreme or abs(x) > WIDE
        self.spent += 1
        if c == 1:
            self.n_observed += 1

    def book_pick(self, i: int) -> None:
        """Count one pick of candidate ``i`` as pending (what ``select`` does)."""
        self.pending[i] += 1
        self.n_pending += 1

    def answer_pick(self, i: int, x: float) -> bool:
        """Clear one pending pick of candidate ``i`` and add its return ``x``.

        Returns:
            False, changing nothing, if ``i`` has no pending pick.
        """
        c = _answer_pick(self.count, self.mean, self.m2, self.pending, self._totals, i, x)
        if c == 0:
            return False
        self.spent += 1
        self.n_pending -= 1
        if c == 1:
            self.n_observed += 1
        return True

    def pooled_std(self) -> float:
        """Pooled within-candidate sample standard deviation of the generation.

        ``sqrt(sum_i m2_i / sum_i (count_i - 1))`` over candidates with at least one
        episode (those with one contribute nothing), NaN while no candidate has two.
        """
        dof = self.spent - self.n_observed
        if dof <= 0:
            return math.nan
        return math.sqrt(self._totals.item(0) / dof) / self._totals.item(1)

    def shared_std(self) -> float:
        """The generation's noise scale, with fallbacks, that the index rules share.

        :meth:`pooled_std` once some candidate has two episodes; before that, the sample
        standard deviation of the first-episode returns across candidates (the spread
        the generation has shown); 0 with fewer than two returns. Scales with the
        returns: an affine change ``a r + b`` (a > 0) multiplies it by ``a``.
        """
        pooled = self.pooled_std()
        if not math.isnan(pooled):
            return pooled
        # No candidate has two episodes, so each mean is that candidate's first return.
        if self.n_observed < 2:
            return 0.0
        firsts = self.mean[self.count > 0]
        with np.errstate(over="ignore", invalid="ignore"):
            spread = float(np.std(firsts, ddof=1))
        if not math.isfinite(spread):  # squares beyond the float range: scale first
            top = float(np.max(np.abs(firsts)))
            spread = float(np.std(firsts / top, ddof=1)) * top
        return spread

    def estimates(self) -> Estimates:
        """A snapshot of the per-candidate estimates (copies, safe to keep)."""
        count = self.count.copy()
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            mean = np.where(count > 0, self.mean, np.nan)
            std = np.where(count > 1, np.sqrt(self.m2 / (count - 1)) / self.m2_scale, np.nan)
            sem = std / np.sqrt(count)
        return Estimates(mean=mean, count=count, std=std, sem=sem)


def _checked_init(init: Callable[..., None]) -> Callable[..., None]:
    """``init`` behind a check that turns a missing or unknown argument into a
    ``ValueError`` listing the parameters (as ``make_allocator`` does), not Python's
    bare ``TypeError``. ``functools.wraps`` keeps the signature readable:
    ``inspect.signature`` and ``help()`` follow ``__wrapped__`` to ``init``'s own."""
    signature = inspect.signature(init)
    params = {k: p for k, p in signature.parameters.items() if k != "self"}
    positional = [
        k for k, p in params.items() if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]

    @functools.wraps(init)
    def checked(self: EvaluationAllocator, *args: Any, **kwargs: Any) -> None:
        try:
            signature.bind(self, *args, **kwargs)
        except TypeError as err:
            name = type(self).__name__
            given = [*positional[: len(args)], *kwargs]
            problem = checks.keyword_problem(name, given, params)
            if problem is None:  # e.g. too many positional arguments
                problem = f"{name}: {err}; allowed: {checks.parameter_list(params)}"
            raise ValueError(problem) from None
        init(self, *args, **kwargs)

    checked.__checks_arguments__ = True  # type: ignore[attr-defined]
    return checked


class EvaluationAllocator(ABC):
    """Decides which candidate of a generation is evaluated next.

    Hyperparameters are constructor arguments, validated there. :meth:`start` begins
    a generation; :meth:`select` and :meth:`observe` alternate (or
    :meth:`select_batch` and several observes); :meth:`estimates` reports.

    Subclasses implement :meth:`_choose` (the rule: which candidate, given
    ``self._stats``); they may override :meth:`_on_start` to set up per-generation
    state and :meth:`_on_observe` to react to each return. The base class does the
    checks and the bookkeeping, so every rule gets the same pending semantics.

    Example::

        alloc = IntervalEstimation(alpha=20)
        alloc.start(len(candidates), budget=10_000)
        for _ in range(10_000):
            i = alloc.select(rng)
            alloc.observe(i, run_episode(candidates[i]))
        fitness = alloc.estimates().mean
    """

    name: ClassVar[str]  # registry short name
    #: True for rules that evaluate every candidate once, in index order, first.
    warms_up: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Put every constructor a subclass defines behind :func:`_checked_init`."""
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is not None and not getattr(init, "__checks_arguments__", False):
            cls.__init__ = _checked_init(init)  # type: ignore[method-assign]

    @_checked_init
    def __init__(self) -> None:
        # An empty generation stands for "not started": its budget of 0 sends select()
        # and observe() to their error branches, so the hot path needs no extra test.
        self._stats: RunningStats = _NOT_STARTED
        # The generator select() checked last: the check costs one comparison per pick.
        # Not None to begin with, or select(None) would pass as already checked.
        self._checked_rng: object = _NO_GENERATOR_CHECKED

    # ----------------------------------------------------------------- contract
    @property
    def stats(self) -> RunningStats:
        """The running statistics of the current generation (read-only for users)."""
        if self._stats is _NOT_STARTED:
            raise ValueError(self._not_started("stats"))
        return self._stats

    @property
    def remaining(self) -> int:
        """Episodes of the budget neither spent nor in flight."""
        return self.stats.remaining

    def start(self, n_candidates: int, budget: int, prior: Prior | None = None) -> None:
        """Begin a generation of ``n_candidates`` with ``budget`` episodes.

        Args:
            n_candidates: population size K, at least 1.
            budget: episodes this generation, at least 1 (at least K for rules that
                evaluate every candidate once first).
            prior: optional beliefs about the candidates; the paper's allocators
                ignore it.
        """
        n = checks.integer(n_candidates, "n_candidates", low=1)
        b = checks.integer(budget, "budget", low=1)
        if self.warms_up and b < n:
            raise ValueError(
                f"{type(self).__name__} evaluates every candidate once first, so the "
                f"budget must be at least n_candidates ({n}); got budget={b}"
            )
        if prior is not None:
            if not isinstance(prior, Prior):
                raise ValueError(f"prior must be a Prior or None; got {prior!r}")
            if prior.mean.shape != (n,):
                raise ValueError(f"prior has {prior.mean.shape[0]} candidates but n_candidates={n}")
        self._stats = RunningStats(n, b)
        self._on_start(prior)

    def select(self, rng: np.random.Generator) -> int:
        """The candidate to evaluate next; the pick is pending until observed.

        Raises:
            ValueError: before :meth:`start`, or when ``rng`` is not a
                ``numpy.random.Generator``.
            RuntimeError: when the budget, counting pending picks, is spent.
        """
        if rng is not self._checked_rng:
            self._checked_rng = checks.generator(rng)
        s = self._stats
        if s.spent + s.n_pending >= s.budget:
            if s is _NOT_STARTED:
                raise ValueError(self._not_started("select()"))
            raise RuntimeError(
                f"the generation's budget of {s.budget} episodes is spent ({s.spent} "
                f"observed, {s.n_pending} pending); call start() for a new generation"
            )
        i = self._choose(rng)
        if i < 0:  # never book a pick on candidate -1 (numpy's last candidate)
            raise RuntimeError(
                f"{type(self).__name__} found no candidate to pick (its rule returned {i}); "
                "this is a bug in evalloc, please report it with the returns that led here"
            )
        s.book_pick(i)
        return i

    def select_batch(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """``k`` picks at once, for ``k`` parallel workers; all are pending.

        Equivalent to ``k`` calls of :meth:`select` with no observe in between, so
        each pick sees the earlier ones as pending.

        Returns:
            (k,) int64 candidate indices, possibly with repeats.

        Raises:
            ValueError: if ``k`` is not a positive integer or before :meth:`start`.
            RuntimeError: if fewer than ``k`` episodes remain (nothing is picked).
        """
        k = checks.integer(k, "k", low=1)
        s = self.stats
        if k > s.remaining:
            raise RuntimeError(
                f"select_batch({k}) asks for more episodes than remain in the budget "
                f"({s.remaining} of {s.budget}); ask for at most {s.remaining}"
            )
        return np.fromiter((self.select(rng) for _ in range(k)), dtype=np.int64, count=k)

    def observe(self, i: int, episode_return: float) -> None:
        """Record the return of one episode of candidate ``i``.

        Raises:
            ValueError: before :meth:`start`; if ``i`` is not an index in
                ``[0, n_candidates)`` with a pending pick; if the return is not a
                finite real number (strings and bools are refused, not converted).
        """
        s = self._stats
        x = episode_return
        # Python ints and floats (what the kernels return) pass on the fast path.
        if type(i) is not int or type(x) is not float:
            i, x = _index_and_return(i, x)
        if not 0 <= i < s.n_candidates:
            if s is _NOT_STARTED:
                raise ValueError(self._not_started("observe()"))
            raise ValueError(
                f"candidate index {i} is out of range; allowed: 0 .. {s.n_candidates - 1}"
            )
        if not -WIDE <= x <= WIDE:  # as cheap as isfinite(x); NaN fails it too
            if not math.isfinite(x):
                raise ValueError(
                    f"the return of candidate {i} (episode {s.spent + 1} of this generation) "
                    f"is {x}; returns must be finite numbers"
                )
            s.extreme = True
        if not s.answer_pick(i, x):
            raise ValueError(
                f"candidate {i} has no pending pick; every observe() must answer a pick "
                f"from select() or select_batch()"
            )
        self._on_observe(i, x)

    def record(self, i: int, episode_return: float) -> None:
        """Record an episode of candidate ``i`` that the allocator did not pick.

        For episodes run elsewhere (a re-evaluation, a log being replayed, a test that
        builds a known state): the return enters the statistics and the budget as an
        observed pick would. The warm-up of the rules that have one still hands out
        every candidate's first pick.

        Raises:
            ValueError: as :meth:`observe`, for a bad index or return.
            RuntimeError: when no episode of the budget is left.
        """
        s = self.stats
        if not (type(i) is int or isinstance(i, np.integer)) or not 0 <= i < s.n_candidates:
            raise ValueError(
                f"record(i, episode_return) needs a candidate index in 0 .. "
                f"{s.n_candidates - 1}, got {i!r}"
            )
        if s.remaining < 1:
            raise RuntimeError(
                f"the generation's budget of {s.budget} episodes is spent; "
                "call start() for a new generation"
            )
        s.book_pick(int(i))
        try:
            self.observe(int(i), episode_return)
        except ValueError:
            s.pending[i] -= 1  # the booking is undone: nothing was recorded
            s.n_pending -= 1
            raise

    def estimates(self) -> Estimates:
        """Per-candidate means, counts, standard deviations and standard errors."""
        return self.stats.estimates()

    # ----------------------------------------------------------- for subclasses
    @abstractmethod
    def _choose(self, rng: np.random.Generator) -> int:
        """The rule: which candidate next. Called only with budget left."""

    def _on_start(self, prior: Prior | None) -> None:  # noqa: B027 (an optional hook)
        """Set up per-generation state; ``self._stats`` is fresh."""

    def _on_observe(self, i: int, x: float) -> None:  # noqa: B027 (an optional hook)
        """React to return ``x`` of candidate ``i``, after the statistics took it."""

    def _not_started(self, what: str) -> str:
        return (
            f"{type(self).__name__}.{what} before start(): call start(n_candidates, budget) first"
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class WarmUpAllocator(EvaluationAllocator):
    """A rule that evaluates candidates once each, in index order, before it applies
    (Algorithms 2 and 3, lines 3-4: "if some p has e(p) = 0, return p", taking the
    first such p).

    The warm-up list is every candidate (:meth:`_warm_up_order`); allocators that read a
    prior may leave out candidates it rules out (:mod:`evalloc.allocators.prior_aware`).

    Pending picks: the warm-up hands out its candidates once each, counting pending
    picks as evaluated (and passing over a candidate already given an episode through
    :meth:`~EvaluationAllocator.record`). If the warm-up is over but no return has
    arrived yet (a batch larger than the warm-up at the start), picks continue round
    robin over the list, as the rule has nothing to go on; afterwards
    :meth:`_choose_after_warm_up` decides.
    """

    warms_up = True

    def _on_start(self, prior: Prior | None) -> None:
        self._warm = self._warm_up_order(prior)
        self._cursor = 0

    def _warm_up_order(self, prior: Prior | None) -> np.ndarray:
        """(m,) int64: the candidates that get a first episode, in the order they get it."""
        return np.arange(self._stats.n_candidates, dtype=np.int64)

    def _choose(self, rng: np.random.Generator) -> int:
        c = self._cursor
        warm = self._warm
        s = self._stats
        if c < warm.shape[0] or s.spent == 0:
            # Algorithm 2/3, line 3: the next candidate of the list with no episode yet
            # (one given an episode through record() is passed over).
            while c < warm.shape[0] and s.count[warm[c]] + s.pending[warm[c]] > 0:
                c += 1
            if c >= warm.shape[0] and s.spent > 0:
                self._cursor = c
                return self._choose_after_warm_up(rng)
            self._cursor = c + 1
            return int(warm[c % warm.shape[0]])
        return self._choose_after_warm_up(rng)

    @abstractmethod
    def _choose_after_warm_up(self, rng: np.random.Generator) -> int:
        """The rule once the warm-up is handed out and some return is known."""


_NOT_STARTED = RunningStats(0, 0)
_NO_GENERATOR_CHECKED = object()


def _index_and_return(i: Any, episode_return: Any) -> tuple[int, float]:
    """``observe``'s arguments as an int and a float, or a ValueError: bools and
    strings are never taken for numbers."""
    ok = not isinstance(i, (bool, np.bool_)) and not isinstance(
        episode_return, (bool, np.bool_, str, bytes)
    )
    if ok:
        try:
            index = operator.index(i)
            if isinstance(episode_return, (int, float, np.integer, np.floating)):
                return index, float(episode_return)
        except TypeError:
            pass
    raise ValueError(
        f"observe(i, episode_return) needs an integer index and a real number; "
        f"got i={i!r}, episode_return={episode_return!r}"
    )


@numba.njit(cache=True)
def _answer_pick(
    count: np.ndarray,
    mean: np.ndarray,
    m2: np.ndarray,
    pending: np.ndarray,
    totals: np.ndarray,
    i: int,
    x: float,
) -> int:
    """:meth:`RunningStats.answer_pick` in compiled code; returns i's new count, or 0
    (and changes nothing) when i has no pending pick. ``totals`` is ``[m2_total,
    m2_scale]``."""
    if pending[i] == 0:
        return 0
    pending[i] -= 1
    c = count[i] + 1
    count[i] = c
    old = mean[i]
    delta = x - old
    new = old + delta / c
    f = totals[1]
    increment = (delta * f) * ((x - new) * f)  # Welford, times m2_scale ** 2 (1.0: exact)
    if not (increment < np.inf and abs(new) < np.inf):
        new, increment = _wide_update(m2, totals, x, old, c)
    # Neither candidate i's sum of squares nor the total may overflow: a stored inf
    # stays inf under every rescaling (the pooled deviation would be inf, then
    # m2_scale would underflow to 0). Rescale first, so both sums stay finite; the
    # increment scales by the same exact power of two. Ordinary returns never enter.
    while not (m2[i] + increment < np.inf and totals[0] + increment < np.inf):
        _rescale(m2, totals)
        increment *= _SHRINK * _SHRINK
    mean[i] = new
    m2[i] += increment
    totals[0] += increment
    return c


_SHRINK = 2.0**-128  # m2_scale steps: exact in binary, 2**-256 on the squares


@numba.njit(cache=True)
def _rescale(m2: np.ndarray, totals: np.ndarray) -> None:
    """Multiply every stored square by ``2**-256`` (and m2_scale by ``2**-128``)."""
    for j in range(m2.shape[0]):
        m2[j] *= _SHRINK * _SHRINK
    totals[0] = 0.0
    for j in range(m2.shape[0]):
        totals[0] += m2[j]
    totals[1] *= _SHRINK


@numba.njit(cache=True)
def _wide_update(
    m2: np.ndarray, totals: np.ndarray, x: float, old: float, c: int
) -> tuple[float, float]:
    """Welford's update for returns whose squares (or differences) overflow a float:
    the new mean without forming ``x - old`` at full size, and the increment at a
    smaller ``m2_scale``, rescaling the stored squares until it is finite."""
    half = 0.5 * x - 0.5 * old  # finite for any finite x and old
    new = x if c == 1 else old + (half / c) * 2.0  # between old and x
    while True:
        f = totals[1]
        increment = ((half * f) * 2.0) * (x * f - new * f)
        if increment < np.inf:
            return new, increment
        _rescale(m2, totals)
