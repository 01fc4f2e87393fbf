"""``check_allocator``: the allocator contract, checked the way gymnasium's ``check_env`` is.

The contract is the one of :mod:`evalloc.allocators.base`::

    alloc.start(n_candidates, budget, prior=None)   # a new generation
    i = alloc.select(rng)                           # pending until observed
    alloc.observe(i, episode_return)                # answers one pending pick of i
    picks = alloc.select_batch(k, rng)              # k pending picks at once
    est = alloc.estimates()                         # means, counts, stds, sems

Every check drives the allocator through that public surface only, never its
internals, so a rule written from scratch is checked as fairly as one derived from
:class:`~evalloc.allocators.base.EvaluationAllocator`. A failed check raises
:class:`ContractError` with one message: what broke, and the few lines that show it.
"""

from __future__ import annotations

import copy
import math
import pickle
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from evalloc.core.records import Estimates, Prior

#: Candidates and episodes of the checks' generations: small, so that the whole check
#: takes a fraction of a second, and with more episodes than candidates, so that every
#: rule with a warm-up gets past it.
N, BUDGET = 7, 60


class ContractError(AssertionError):
    """A contract check failed; the message says what broke and how to see it."""


def _fail(what: str, how: str) -> ContractError:
    return ContractError(f"{what}\nTo see it:\n    " + how.strip().replace("\n", "\n    "))


def episode_return(i: int, env: np.random.Generator, scale: float = 1.0) -> float:
    """The checks' episodes: candidate ``i`` returns ``scale * (-500 + 10 i + 50 noise)``."""
    return scale * (-500.0 + 10.0 * i + 50.0 * float(env.standard_normal()))


def check_allocator(allocator_or_factory: Any, *, skip: tuple[str, ...] = ()) -> None:
    """Check that an allocator honours evalloc's allocator contract.

    Args:
        allocator_or_factory: an allocator, or a function of no arguments that builds
            a new one (``lambda: MyRule(tau=5.0)``). An allocator is copied
            (``copy.deepcopy``) for every fresh one the checks need.
        skip: names of checks to leave out (the keys of :data:`ALLOCATOR_CHECKS`), for
            a rule that deliberately differs; say why where you skip.

    Raises:
        ContractError: at the first check that fails, saying what broke and showing
            the few calls that reproduce it.
        ValueError: for an unknown name in ``skip``.

    Example::

        from evalloc.testing import check_allocator

        def test_my_rule_honours_the_contract():
            check_allocator(lambda: MyRule(tau=5.0))
    """
    unknown = sorted(set(skip) - set(ALLOCATOR_CHECKS))
    if unknown:
        raise ValueError(
            f"skip names no check {', '.join(unknown)}; checks: {', '.join(ALLOCATOR_CHECKS)}"
        )
    make = _factory(allocator_or_factory)
    for name, check in ALLOCATOR_CHECKS.items():
        if name in skip:
            continue
        try:
            check(make)
        except ContractError:
            raise
        except Exception as err:
            what = (check.__doc__ or "").strip().split("\n\n")[0].replace("\n   ", "")
            raise _fail(
                f"the check {name!r} ({' '.join(what.split())}) stopped on "
                f"{type(err).__name__}: {err}",
                "from evalloc.testing import allocator_check\n"
                f"allocator_check.check_{name}(factory)  # shows the traceback",
            ) from err


def _factory(allocator_or_factory: Any) -> Callable[[], Any]:
    is_class = isinstance(allocator_or_factory, type)
    if not is_class and all(hasattr(allocator_or_factory, m) for m in CONTRACT_METHODS):
        template = allocator_or_factory
        return lambda: copy.deepcopy(template)
    if callable(allocator_or_factory):
        made = allocator_or_factory()
        missing = [m for m in CONTRACT_METHODS if not callable(getattr(made, m, None))]
        if missing:
            raise _fail(
                f"the factory built {made!r}, which has no {', '.join(missing)}: an "
                f"allocator needs {', '.join(CONTRACT_METHODS)}",
                "alloc = factory()\nprint(type(alloc), dir(alloc))",
            )
        return allocator_or_factory
    raise ValueError(
        "check_allocator needs an allocator (with start, select, observe, select_batch "
        "and estimates) or a function of no arguments that builds one; "
        f"got {allocator_or_factory!r}"
    )


CONTRACT_METHODS = ("start", "select", "observe", "select_batch", "estimates")


def _name(alloc: Any) -> str:
    return type(alloc).__name__


def _run(
    alloc: Any, n: int, budget: int, seed: int, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """One generation, select and observe alternating; the picks and the returns."""
    rng, env = np.random.default_rng(seed), np.random.default_rng(seed + 1)
    alloc.start(n, budget)
    picks, returns = [], []
    for t in range(budget):
        i = alloc.select(rng)
        if not _is_index(i, n):
            raise _fail(
                f"{_name(alloc)}.select returned {i!r} at episode {t} of a generation of "
                f"{n} candidates; it must return an int in 0 .. {n - 1}",
                _loop_repro(n, budget, seed, t, scale),
            )
        x = episode_return(int(i), env, scale)
        alloc.observe(int(i), x)
        picks.append(int(i))
        returns.append(x)
    return np.array(picks, dtype=np.int64), np.array(returns)


def _loop_repro(n: int, budget: int, seed: int, stop: int, scale: float = 1.0) -> str:
    return (
        f"from evalloc.testing.allocator_check import episode_return\n"
        f"rng, env = np.random.default_rng({seed}), np.random.default_rng({seed + 1})\n"
        f"alloc = factory(); alloc.start({n}, {budget})\n"
        f"for t in range({stop + 1}):\n"
        f"    i = alloc.select(rng); print(t, i)\n"
        f"    alloc.observe(int(i), episode_return(int(i), env, {scale}))"
    )


def _first_difference(a: np.ndarray, b: np.ndarray) -> int | None:
    """The first position at which two equally long pick sequences differ, or None."""
    differ = np.flatnonzero(a != b)
    return int(differ[0]) if differ.size else None


def _is_index(i: Any, n: int) -> bool:
    integral = isinstance(i, (int, np.integer)) and not isinstance(i, (bool, np.bool_))
    return integral and 0 <= int(i) < n


def _check_estimates(alloc: Any, picks: np.ndarray, returns: np.ndarray, how: str) -> None:
    est = alloc.estimates()
    n = int(np.bincount(picks).shape[0]) if picks.size else 0
    if not isinstance(est, Estimates):
        raise _fail(f"{_name(alloc)}.estimates() returned {est!r}, not an Estimates", how)
    k = est.count.shape[0]
    if any(np.shape(a) != (k,) for a in (est.mean, est.std, est.sem)) or k < n:
        raise _fail(
            f"{_name(alloc)}.estimates() has fields of shapes {np.shape(est.mean)}, "
            f"{np.shape(est.count)}, {np.shape(est.std)}, {np.shape(est.sem)}; each must be "
            "(n_candidates,)",
            how,
        )
    for i in range(k):
        xs = returns[picks == i]
        want = (
            xs.size,
            xs.mean() if xs.size else math.nan,
            xs.std(ddof=1) if xs.size > 1 else math.nan,
        )
        got = (int(est.count[i]), float(est.mean[i]), float(est.std[i]))
        same = got[0] == want[0] and all(
            (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
            for a, b in zip(got[1:], want[1:], strict=True)
        )
        if not same:
            raise _fail(
                f"{_name(alloc)}.estimates() for candidate {i} gives count, mean, std "
                f"{got}, but its {xs.size} observed returns give {want} (NaN mean without "
                "a return, NaN std with fewer than two)",
                how + "\nprint(alloc.estimates())",
            )


# ------------------------------------------------------------------- the checks


def check_full_generation(make: Callable[[], Any]) -> None:
    """select/observe alternate until the budget is spent; the estimates are the
    returns' own counts, means and standard deviations; one more select is refused."""
    alloc = make()
    picks, returns = _run(alloc, N, BUDGET, seed=3)
    how = _loop_repro(N, BUDGET, 3, BUDGET - 1)
    _check_estimates(alloc, picks, returns, how)
    try:
        alloc.select(np.random.default_rng(0))
    except RuntimeError:
        return
    except Exception as err:
        raise _fail(
            f"{_name(alloc)}.select after the budget of {BUDGET} was spent raised "
            f"{type(err).__name__}: {err}; it must raise RuntimeError",
            how + "\nalloc.select(rng)",
        ) from None
    raise _fail(
        f"{_name(alloc)}.select after the budget of {BUDGET} was spent returned a pick; "
        "it must raise RuntimeError (the budget counts every episode)",
        how + "\nalloc.select(rng)",
    )


def check_same_generator_same_picks(make: Callable[[], Any]) -> None:
    """Two fresh allocators given generators of the same seed make the same picks."""
    a, _ = _run(make(), N, BUDGET, seed=11)
    b, _ = _run(make(), N, BUDGET, seed=11)
    t = _first_difference(a, b)
    if t is not None:
        raise _fail(
            f"two fresh allocators with generators of one seed picked differently at "
            f"episode {t} ({a[t]} and {b[t]}); all randomness must come from the rng "
            "argument (no global random state, no clock)",
            _loop_repro(N, BUDGET, 11, t) + "\n# ... twice, with two factory() allocators",
        )


def check_reuse_across_generations(make: Callable[[], Any]) -> None:
    """``start`` begins afresh: a reused allocator picks as a new one does."""
    reused = make()
    _run(reused, N, BUDGET + 1, seed=1)  # 61 episodes: a cursor kept over would show
    second, returns = _run(reused, 4, 30, seed=2)
    fresh, _ = _run(make(), 4, 30, seed=2)
    how = (
        _loop_repro(N, BUDGET + 1, 1, BUDGET)
        + "\n# then the same allocator, and a fresh one, through "
        + "start(4, 30) with seed 2"
    )
    t = _first_difference(second, fresh)
    if t is not None:
        raise _fail(
            f"after a first generation, start(4, 30) did not begin afresh: at episode {t} "
            f"the reused allocator picked {second[t]}, a new one {fresh[t]}; start must "
            "forget the previous generation",
            how,
        )
    _check_estimates(reused, second, returns, how)


def check_pending_picks(make: Callable[[], Any]) -> None:
    """Each observe answers one pending pick: a second answer to one pick, or an answer
    for a candidate with none pending, is refused with ValueError, and changes nothing."""
    alloc = make()
    rng = np.random.default_rng(0)
    alloc.start(N, BUDGET)
    i = int(alloc.select(rng))
    other = (i + 1) % N
    how = (
        f"alloc = factory(); alloc.start({N}, {BUDGET})\n"
        "i = alloc.select(np.random.default_rng(0))\n"
    )
    _refused(
        alloc,
        lambda: alloc.observe(other, 1.0),
        f"observe({other}, 1.0) with only {i} pending",
        how + f"alloc.observe({other}, 1.0)",
    )
    alloc.observe(i, 1.0)
    _refused(
        alloc,
        lambda: alloc.observe(i, 1.0),
        f"a second observe({i}, 1.0) for one pick",
        how + "alloc.observe(i, 1.0)\nalloc.observe(i, 1.0)",
    )
    est = alloc.estimates()
    if int(np.sum(est.count)) != 1:
        raise _fail(
            f"{_name(alloc)} counted {int(np.sum(est.count))} episodes after one select, one "
            "accepted observe and two refused ones; refused calls must change nothing",
            how + "# ... the refused observes\nprint(alloc.estimates().count)",
        )


def check_budget_counts_pending_picks(make: Callable[[], Any]) -> None:
    """Pending picks count against the budget: with the budget in flight, select is
    refused (RuntimeError), and so is a batch larger than what remains."""
    alloc = make()
    rng = np.random.default_rng(0)
    alloc.start(N, N + 3)
    for _ in range(N + 3):
        alloc.select(rng)
    how = (
        f"alloc = factory(); alloc.start({N}, {N + 3})\n"
        f"for _ in range({N + 3}): alloc.select(rng)\n"
    )
    _raises(
        alloc,
        RuntimeError,
        lambda: alloc.select(rng),
        f"select with all {N + 3} episodes of the budget pending",
        how + "alloc.select(rng)",
    )
    alloc = make()
    alloc.start(N, 20)
    alloc.select_batch(15, rng)
    _raises(
        alloc,
        RuntimeError,
        lambda: alloc.select_batch(6, rng),
        "select_batch(6) with 5 episodes left",
        "alloc.start(7, 20)\nalloc.select_batch(15, rng)\nalloc.select_batch(6, rng)",
    )
    if alloc.select_batch(5, rng).shape != (5,):
        raise _fail(
            f"{_name(alloc)}.select_batch(5) after a refused select_batch(6) did not give "
            "5 picks; a refused batch must pick nothing",
            "alloc.start(7, 20); alloc.select_batch(15, rng)\n"
            "try: alloc.select_batch(6, rng)\nexcept RuntimeError: pass\n"
            "print(alloc.select_batch(5, rng))",
        )


def check_select_batch_is_k_selects(make: Callable[[], Any]) -> None:
    """``select_batch(k, rng)`` picks what k selects without observes would, as a (k,)
    int64 array; the returns of a batch may arrive in any order."""
    n, k = N, 25
    batched, sequential = make(), make()
    for alloc in (batched, sequential):
        alloc.start(n, 100)
    env_a, env_b = np.random.default_rng(5), np.random.default_rng(5)
    rng_a, rng_b = np.random.default_rng(6), np.random.default_rng(6)
    for _ in range(30):
        i, j = int(batched.select(rng_a)), int(sequential.select(rng_b))
        batched.observe(i, episode_return(i, env_a))
        sequential.observe(j, episode_return(j, env_b))
    batch = batched.select_batch(k, rng_a)
    one_by_one = np.array([int(sequential.select(rng_b)) for _ in range(k)])
    how = (
        f"two allocators, start({n}, 100), 30 select/observe with the same generators,\n"
        f"then a.select_batch({k}, rng_a) against {k} times b.select(rng_b)"
    )
    if not isinstance(batch, np.ndarray) or batch.shape != (k,) or batch.dtype != np.int64:
        raise _fail(
            f"{_name(batched)}.select_batch({k}) returned {batch!r}; it must be a ({k},) "
            "int64 array",
            how,
        )
    t = _first_difference(batch, one_by_one)
    if t is not None:
        raise _fail(
            f"select_batch({k}) differs from {k} selects at pick {t} ({batch[t]} against "
            f"{one_by_one[t]}); a batch must be the picks of k selects with no observe "
            "between them",
            how,
        )
    for i in batch[::-1]:  # returns arrive in any order
        batched.observe(int(i), episode_return(int(i), env_a))
    if int(np.sum(batched.estimates().count)) != 30 + k:
        raise _fail(
            f"after answering the {k} picks of a batch in reverse order, the estimates "
            f"count {int(np.sum(batched.estimates().count))} episodes, not {30 + k}",
            how + "\nfor i in batch[::-1]: a.observe(int(i), ...)",
        )


def check_bad_input_is_refused(make: Callable[[], Any]) -> None:
    """Bad arguments raise ValueError before anything changes: sizes that are not
    positive integers, a generator that is not a numpy Generator, an index out of range,
    a return that is not a finite number, a prior of the wrong size."""
    alloc = make()
    base = "alloc = factory()\n"
    for n, b in ((0, 10), (-1, 10), (2.5, 10), ("3", 10), (True, 10), (3, 0), (3, None)):
        _refused(
            alloc,
            partial(alloc.start, n, b),
            f"start({n!r}, {b!r})",
            base + f"alloc.start({n!r}, {b!r})",
        )
    prior = Prior(mean=np.zeros(N - 1), std=np.ones(N - 1))
    _refused(
        alloc,
        lambda: alloc.start(N, BUDGET, prior=prior),
        f"start({N}, {BUDGET}, prior=<a prior of {N - 1} candidates>)",
        base + f"alloc.start({N}, {BUDGET}, prior=Prior(mean=np.zeros({N - 1}), "
        f"std=np.ones({N - 1})))",
    )
    alloc.start(N, BUDGET)
    for rng in (0, None, np.random.RandomState(0)):
        _refused(
            alloc,
            partial(alloc.select, rng),
            f"select({rng!r})",
            base + f"alloc.start({N}, {BUDGET})\nalloc.select({rng!r})",
        )
    _refused(
        alloc,
        lambda: alloc.select_batch(0, np.random.default_rng(0)),
        "select_batch(0, rng)",
        base + f"alloc.start({N}, {BUDGET})\nalloc.select_batch(0, np.random.default_rng(0))",
    )
    i = int(alloc.select(np.random.default_rng(0)))
    how = base + f"alloc.start({N}, {BUDGET})\ni = alloc.select(np.random.default_rng(0))\n"
    for j in (-1, N, 1.5, "0", None):
        _refused(
            alloc,
            partial(alloc.observe, j, 1.0),
            f"observe({j!r}, 1.0)",
            how + f"alloc.observe({j!r}, 1.0)",
        )
    for x in (math.nan, math.inf, -math.inf, "1.0", None, True):
        _refused(
            alloc,
            partial(alloc.observe, i, x),
            f"observe(i, {x!r})",
            how + f"alloc.observe(i, {x!r})",
        )
    alloc.observe(i, 1.0)  # the pick is still pending: nothing refused changed it
    if int(np.sum(alloc.estimates().count)) != 1:
        raise _fail(
            f"{_name(alloc)} counted {int(np.sum(alloc.estimates().count))} episodes after "
            "one accepted observe and many refused ones; refused calls must change nothing",
            how + "# ... the refused observes, then alloc.observe(i, 1.0)\n"
            "print(alloc.estimates().count)",
        )


def check_any_finite_scale(make: Callable[[], Any]) -> None:
    """Every pick is a valid index, and the estimates stay right, whatever the finite
    scale of the returns: from 1e-300 to 1e300, of either sign."""
    for scale in (1e-300, 1e-150, 1e150, 1e300 / 700.0, -1e300 / 700.0):  # |x| <= 1e300
        alloc = make()
        try:
            picks, returns = _run(alloc, N, BUDGET, seed=4, scale=scale)
        except ContractError:
            raise
        except Exception as err:
            raise _fail(
                f"{_name(alloc)} failed on returns of scale {scale:g}: "
                f"{type(err).__name__}: {err}; every finite return must work",
                _loop_repro(N, BUDGET, 4, BUDGET - 1, scale),
            ) from None
        est = alloc.estimates()
        seen, two = np.asarray(est.count) > 0, np.asarray(est.count) > 1
        if not (
            np.all(np.isfinite(np.asarray(est.mean)[seen]))
            and np.all(np.isfinite(np.asarray(est.std)[two]))
        ):
            raise _fail(
                f"{_name(alloc)}.estimates() has non-finite means or standard deviations "
                f"for returns of scale {scale:g}: means {est.mean}, stds {est.std}",
                _loop_repro(N, BUDGET, 4, BUDGET - 1, scale) + "\nprint(alloc.estimates())",
            )
        if int(np.sum(est.count)) != BUDGET or not np.array_equal(
            np.asarray(est.count), np.bincount(picks, minlength=N)
        ):
            raise _fail(
                f"{_name(alloc)}.estimates() counts {est.count} for returns of scale "
                f"{scale:g}, but the picks were {np.bincount(picks, minlength=N)}",
                _loop_repro(N, BUDGET, 4, BUDGET - 1, scale) + "\nprint(alloc.estimates())",
            )
        del returns


def check_copy_and_pickle_continue_identically(make: Callable[[], Any]) -> None:
    """A copy (``copy.deepcopy``) or a pickle taken mid-generation, with a copy of the
    generator, continues with the same picks and estimates as the original."""
    alloc = make()
    rng, env = np.random.default_rng(8), np.random.default_rng(9)
    alloc.start(N, BUDGET)
    for _ in range(BUDGET // 2):
        i = int(alloc.select(rng))
        alloc.observe(i, episode_return(i, env))
    pending = int(alloc.select(rng))  # one pick in flight when the copies are taken
    try:
        copies = {
            "copy.deepcopy": copy.deepcopy(alloc),
            "pickle": pickle.loads(pickle.dumps(alloc)),
        }
    except Exception as err:
        raise _fail(
            f"{_name(alloc)} could not be copied or pickled mid-generation: "
            f"{type(err).__name__}: {err}; run backends and checkpoints need both",
            f"alloc = factory(); alloc.start({N}, {BUDGET}); ...\npickle.dumps(alloc)",
        ) from None
    state = (copy.deepcopy(rng), copy.deepcopy(env))
    original = _continue(alloc, pending, rng, env)
    for how, twin in copies.items():
        r, e = copy.deepcopy(state[0]), copy.deepcopy(state[1])
        again = _continue(twin, pending, r, e)
        if not np.array_equal(original[0], again[0]) or not np.array_equal(
            original[1], again[1], equal_nan=True
        ):
            t = _first_difference(original[0], again[0])
            where = "the final estimates" if t is None else f"pick {t} after the copy"
            raise _fail(
                f"{_name(alloc)} restored with {how} mid-generation continued differently "
                f"from the original (first difference: {where}); a copy must carry all "
                "of the generation's state",
                f"alloc = factory(); alloc.start({N}, {BUDGET})\n"
                f"... {BUDGET // 2} select/observe, one more select (pending)\n"
                f"twin = {how}(alloc)  # and copy the generators\n"
                "continue both with the same returns and compare the picks",
            )


def _continue(
    alloc: Any, pending: int, rng: np.random.Generator, env: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    alloc.observe(pending, episode_return(pending, env))
    picks = []
    while int(np.sum(alloc.estimates().count)) < BUDGET:
        i = int(alloc.select(rng))
        alloc.observe(i, episode_return(i, env))
        picks.append(i)
    return np.array(picks), np.asarray(alloc.estimates().mean)


def _refused(alloc: Any, call: Callable[[], Any], what: str, how: str) -> None:
    _raises(alloc, ValueError, call, what, how)


def _raises(
    alloc: Any, kind: type[Exception], call: Callable[[], Any], what: str, how: str
) -> None:
    try:
        call()
    except kind:
        return
    except Exception as err:
        raise _fail(
            f"{_name(alloc)}: {what} raised {type(err).__name__}: {err}; it must raise "
            f"{kind.__name__} with a message saying what is allowed",
            how,
        ) from None
    raise _fail(f"{_name(alloc)}: {what} was accepted; it must raise {kind.__name__}", how)


#: The checks :func:`check_allocator` runs, in order, by name (for ``skip``).
ALLOCATOR_CHECKS: dict[str, Callable[[Callable[[], Any]], None]] = {
    "full_generation": check_full_generation,
    "same_generator_same_picks": check_same_generator_same_picks,
    "reuse_across_generations": check_reuse_across_generations,
    "pending_picks": check_pending_picks,
    "budget_counts_pending_picks": check_budget_counts_pending_picks,
    "select_batch_is_k_selects": check_select_batch_is_k_selects,
    "bad_input_is_refused": check_bad_input_is_refused,
    "any_finite_scale": check_any_finite_scale,
    "copy_and_pickle_continue_identically": check_copy_and_pickle_continue_identically,
}
