"""Compiled rules: an allocator's choose/observe pair over its per-generation record.

The compiled generation loop (:class:`evalloc.runtime.compiled.GenerationRunner`) runs
a whole generation, choices and episodes, in one numba call. It knows no allocator by
name: it calls two generic functions of this module, :func:`choose` and :func:`observe`,
on the allocator's *record*, and numba resolves them by the record's type. An allocator
takes part by

1. keeping its per-generation state as one ``NamedTuple`` of arrays and numbers (its
   record; every field with its shape and dtype in a comment, as optax and evosax keep
   theirs), whose first field is ``stats``, the generation's
   :class:`~evalloc.allocators.base.StatsRecord`. The allocator's Python methods read
   and write the same arrays, so the two paths share one state and a generation may
   move from one to the other at any episode (nothing is copied, nothing written back);
2. naming the record's class as its ``state_type`` and returning the record from
   ``_record()`` (:meth:`~evalloc.allocators.base.EvaluationAllocator.compiled_record`);
3. registering its compiled pair for that class with :func:`register`, in its own module:

   - ``choose(state, rng) -> int``: the next candidate (the loop books the pick), or
     :data:`ASK_SHARED_STD` (the rule needs :meth:`~evalloc.allocators.base.
     RunningStats.shared_std` before any candidate has two episodes, which is numpy's
     ``np.std``; the loop returns to Python for that one number, puts it in
     ``state.stats.shared`` and calls again), or :data:`FALLBACK` (returns outside the
     range the compiled rule covers, such as beyond 1e50: the loop spends the rest of
     the generation through the Python ``select``/``observe``, on the same state);
   - ``observe(state, i, x)``: the rule's own bookkeeping after the statistics took
     return ``x`` of candidate ``i`` (the loop calls :func:`answer` first).

Why overloads: numba specializes the generation loop for each record type and inlines
that rule's pair, so every rule gets its own kernel (no indirect call per episode), and
the kernels are cached on disk (``cache=True``), which numba does not do for loops that
take functions as arguments. Adding a rule touches only its own module.

The helpers below are the parts the rules share: :func:`answer` (select's booking and
observe's update), :func:`warm_up_pick` (the warm-up of
:class:`~evalloc.allocators.base.WarmUpAllocator`, which its Python ``_choose`` calls
too) and :func:`shared_std` (the compiled side of ``RunningStats.shared_std``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba.extending import overload

from evalloc.allocators.base import (
    AFTER_WARM_UP,
    EXTREME,
    N_OBSERVED,
    N_PENDING,
    SPENT,
    WIDE,
    _answer_pick,
    warm_up_pick,
)

ASK_SHARED_STD = -2  # choose's answer: hand in shared_std() and call again
FALLBACK = -3  # choose's answer: continue this generation in Python

#: Record types whose rule never reads a return (the loop may run their episodes in
#: any grouping, e.g. two mountain-car episodes side by side).
IGNORES_RETURNS: set[type] = set()
#: Every registered record type.
REGISTERED: set[type] = set()


def choose(state: Any, rng: np.random.Generator) -> int:
    """The registered rule's next candidate for ``state`` (compiled code only)."""
    raise TypeError("compiled_rule.choose runs inside numba-compiled code only")


def observe(state: Any, i: int, x: float) -> None:
    """The registered rule's bookkeeping for return ``x`` of ``i`` (compiled code only)."""
    raise TypeError("compiled_rule.observe runs inside numba-compiled code only")


def register(
    state_type: type,
    choose_rule: Callable[..., int],
    observe_rule: Callable[..., None],
    ignores_returns: bool = False,
) -> None:
    """Make ``choose``/``observe`` (numba functions) the compiled rule for records of
    ``state_type`` (a NamedTuple class whose first field is ``stats``)."""
    if state_type._fields[:1] != ("stats",):  # type: ignore[attr-defined]
        raise ValueError(f"{state_type.__name__}'s first field must be stats, a StatsRecord")

    def mine(state: Any) -> bool:  # a numba type: a NamedTuple of this class?
        return getattr(state, "instance_class", None) is state_type

    # (numba wants the implementation's signature, annotations included, to be the
    # typing function's.)
    def choose_impl(state: Any, rng: Any) -> Any:
        return choose_rule(state, rng)

    def observe_impl(state: Any, i: Any, x: Any) -> Any:
        return observe_rule(state, i, x)

    @overload(choose, jit_options={"cache": True})
    def _choose(state: Any, rng: Any) -> Any:
        return choose_impl if mine(state) else None

    @overload(observe, jit_options={"cache": True})
    def _observe(state: Any, i: Any, x: Any) -> Any:
        return observe_impl if mine(state) else None

    REGISTERED.add(state_type)
    if ignores_returns:
        IGNORES_RETURNS.add(state_type)


@numba.njit(cache=True, inline="always")
def answer(stats: Any, i: int, x: float) -> None:
    """``select``'s booking of candidate ``i`` and ``observe``'s update with its return
    ``x`` (after ``observe``'s checks; the built-in domains' returns are finite)."""
    counters = stats.counters
    stats.pending[i] += 1
    counters[N_PENDING] += 1
    c = _answer_pick(stats.counts, stats.mean, stats.m2, stats.pending, stats.totals, i, x)
    counters[SPENT] += 1
    counters[N_PENDING] -= 1
    if c == 1:
        counters[N_OBSERVED] += 1
    if abs(x) > WIDE:
        counters[EXTREME] = 1


@numba.njit(cache=True, inline="always")
def shared_std(stats: Any) -> float:
    """:meth:`~evalloc.allocators.base.RunningStats.shared_std`, or -1.0 when it is
    numpy's ``np.std`` of the first returns (no candidate has two episodes yet) or the
    returns are beyond :data:`~evalloc.allocators.base.WIDE`: then Python computes it
    and hands it in through ``stats.shared``, used once."""
    counters = stats.counters
    dof = counters[SPENT] - counters[N_OBSERVED]
    plain = counters[EXTREME] == 0 and stats.totals[1] == 1.0
    if plain and dof > 0:
        return math.sqrt(stats.totals[0] / dof) / stats.totals[1]
    if plain and counters[N_OBSERVED] < 2:
        return 0.0
    given = stats.shared[0]
    if math.isnan(given):
        return -1.0
    stats.shared[0] = np.nan
    return given


__all__ = [
    "AFTER_WARM_UP",
    "ASK_SHARED_STD",
    "FALLBACK",
    "IGNORES_RETURNS",
    "REGISTERED",
    "answer",
    "choose",
    "observe",
    "register",
    "shared_std",
    "warm_up_pick",
]
