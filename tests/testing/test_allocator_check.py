"""check_allocator passes a correct rule and names the defect of each broken one.

The broken rules are written from scratch against the public contract (no evalloc base
class), so the kit is shown to check the contract, not evalloc's implementation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from evalloc.core.records import Estimates, Prior
from evalloc.testing import ALLOCATOR_CHECKS, ContractError, check_allocator


class RoundRobin:
    """A correct allocator in plain Python: candidates in turn, the contract's checks."""

    def __init__(self) -> None:
        self.n = 0

    def start(self, n_candidates, budget, prior=None):
        for value, what in ((n_candidates, "n_candidates"), (budget, "budget")):
            if type(value) is not int or value < 1:
                raise ValueError(f"{what} must be an integer >= 1, got {value!r}")
        if prior is not None and (
            not isinstance(prior, Prior) or prior.mean.shape != (n_candidates,)
        ):
            raise ValueError(f"prior must be a Prior of {n_candidates} candidates")
        self.n, self.budget, self.cursor = n_candidates, budget, 0
        self.pending = [0] * n_candidates
        self.returns: list[list[float]] = [[] for _ in range(n_candidates)]

    def select(self, rng):
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {rng!r}")
        if self.n == 0:
            raise ValueError("select() before start()")
        if sum(map(len, self.returns)) + sum(self.pending) >= self.budget:
            raise RuntimeError("the budget is spent")
        i = self.pick(rng)
        self.pending[i] += 1
        return i

    def pick(self, rng):
        i = self.cursor % self.n
        self.cursor += 1
        return i

    def select_batch(self, k, rng):
        if type(k) is not int or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        if k > self.budget - sum(map(len, self.returns)) - sum(self.pending):
            raise RuntimeError("fewer than k episodes remain")
        return np.array([self.select(rng) for _ in range(k)], dtype=np.int64)

    def observe(self, i, x):
        if type(i) is not int or not 0 <= i < self.n:
            raise ValueError(f"i must be an index in 0 .. {self.n - 1}, got {i!r}")
        if type(x) is not float or not math.isfinite(x):
            raise ValueError(f"the return must be a finite float, got {x!r}")
        if self.pending[i] == 0:
            raise ValueError(f"candidate {i} has no pending pick")
        self.pending[i] -= 1
        self.returns[i].append(x)

    def estimates(self):
        count = np.array([len(r) for r in self.returns], dtype=np.int64)
        mean = np.array([np.mean(r) if r else np.nan for r in self.returns])
        # Scaled before squaring, so that returns near 1e300 give a finite deviation.
        top = [max(map(abs, r)) or 1.0 if r else 1.0 for r in self.returns]
        std = np.array(
            [
                np.std(np.divide(r, t), ddof=1) * t if len(r) > 1 else np.nan
                for r, t in zip(self.returns, top, strict=True)
            ]
        )
        return Estimates(mean=mean, count=count, std=std, sem=std / np.sqrt(count))


class GlobalRandom(RoundRobin):
    def pick(self, rng):
        return int(np.random.randint(self.n))  # noqa: NPY002 - the defect under test


class NeverResets(RoundRobin):
    def start(self, n_candidates, budget, prior=None):
        cursor = getattr(self, "cursor", 0)
        super().start(n_candidates, budget, prior)
        self.cursor = cursor


class AcceptsNaN(RoundRobin):
    def observe(self, i, x):
        if isinstance(x, float) and math.isnan(x):
            return
        super().observe(i, x)


class IgnoresPending(RoundRobin):
    def observe(self, i, x):
        self.pending[i] = max(self.pending[i], 1)
        super().observe(i, x)


class BudgetIgnoresPending(RoundRobin):
    def select(self, rng):
        if sum(map(len, self.returns)) >= self.budget:
            raise RuntimeError("the budget is spent")
        i = self.pick(rng)
        self.pending[i] += 1
        return i


class ShuffledBatch(RoundRobin):
    def select_batch(self, k, rng):
        return super().select_batch(k, rng)[::-1].copy()


class OutOfRange(RoundRobin):
    def pick(self, rng):
        return -1 if self.cursor == 40 else super().pick(rng)


class SquaresOverflow(RoundRobin):
    def estimates(self):  # the variance as E[x^2] - E[x]^2, whose squares overflow
        est = super().estimates()
        with np.errstate(over="ignore", invalid="ignore"):
            x2 = np.array([np.mean(np.square(r)) if r else np.nan for r in self.returns])
            std = np.sqrt((x2 - est.mean**2) * est.count / (est.count - 1))
        return Estimates(mean=est.mean, count=est.count, std=std, sem=est.sem)


class LosesStateInCopies(RoundRobin):
    def __getstate__(self):
        state = dict(self.__dict__)
        state["cursor"] = 0
        return state


class WrongMeans(RoundRobin):
    def estimates(self):
        est = super().estimates()
        return Estimates(mean=est.mean + 1.0, count=est.count, std=est.std, sem=est.sem)


def test_a_correct_rule_written_from_scratch_passes():
    check_allocator(RoundRobin)
    check_allocator(RoundRobin())  # an instance is copied for every check


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (GlobalRandom, "all randomness must come from the rng argument"),
        (NeverResets, "start must forget the previous generation"),
        (AcceptsNaN, r"observe\(i, nan\) was accepted; it must raise ValueError"),
        (IgnoresPending, r"observe\(1, 1.0\) with only 0 pending was accepted"),
        (BudgetIgnoresPending, "select with all 10 episodes of the budget pending was accepted"),
        (ShuffledBatch, r"select_batch\(25\) differs from 25 selects at pick 0"),
        (OutOfRange, r"select returned -1 at episode 40 of a generation of 7 candidates"),
        (SquaresOverflow, "non-finite means or standard deviations for returns of scale"),
        (LosesStateInCopies, "restored with copy.deepcopy mid-generation continued differently"),
        (WrongMeans, r"estimates\(\) for candidate 0 gives count, mean, std"),
    ],
)
def test_each_defect_fails_with_one_message_saying_what_and_how_to_see_it(broken, message):
    with pytest.raises(ContractError, match=message) as failure:
        check_allocator(broken)
    assert "To see it:\n    " in str(failure.value)


def test_skip_leaves_out_a_named_check_and_refuses_unknown_names():
    check_allocator(AcceptsNaN, skip=("bad_input_is_refused",))
    with pytest.raises(ValueError, match="skip names no check nope; checks: full_generation"):
        check_allocator(RoundRobin, skip=("nope",))
    assert "copy_and_pickle_continue_identically" in ALLOCATOR_CHECKS


def test_what_is_not_an_allocator_is_refused():
    with pytest.raises(ValueError, match="check_allocator needs an allocator"):
        check_allocator(3)
    with pytest.raises(ContractError, match="which has no start, select, observe"):
        check_allocator(lambda: object())


def test_an_unexpected_exception_becomes_one_message_naming_the_check():
    class Crashes(RoundRobin):
        def select_batch(self, k, rng):
            raise KeyError("boom")

    with pytest.raises(ContractError, match=r"the check 'budget_counts_pending_picks'"):
        check_allocator(Crashes)
