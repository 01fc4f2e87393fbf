"""``check_searcher``: the ask/tell contract of :class:`evalloc.core.protocols.Searcher`.

(A prior hook's ``check_compatible(searcher)`` is something else: it asks whether that
hook can read a searcher, e.g. whether the searcher knows its candidates' parents.)

The checks see candidates only through the policies they give in a domain: two
candidates are the same when their policies return the same on the same starts, so a
searcher whose candidates are arrays, genomes or anything else is checked alike.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from evalloc.allocators.uniform import Uniform
from evalloc.core.records import Estimates
from evalloc.domains import get_domain
from evalloc.runtime.loop import run_online
from evalloc.testing.allocator_check import ContractError, _fail

SearcherFactory = Callable[[np.random.Generator], Any]


def estimates_of(mean: Any, count: Any) -> Estimates:
    """Estimates with these means and counts (NaN where the count is 0), for ``tell``."""
    mean = np.asarray(mean, dtype=np.float64)
    count = np.asarray(count, dtype=np.int64)
    nan = np.full(mean.shape, np.nan)
    return Estimates(mean=np.where(count > 0, mean, np.nan), count=count, std=nan, sem=nan)


def check_searcher(
    searcher_factory: SearcherFactory, domain: Any = "mountain-car", *, generations: int = 3
) -> None:
    """Check that a searcher honours evalloc's ask/tell contract in ``domain``.

    Checked: ``ask`` gives a non-empty list, the same candidates until ``tell`` (asking
    again or building policies changes nothing); every policy runs in the domain;
    the same generator gives the same generations; an unevaluated candidate (count 0)
    is learned from as the worst, whatever its mean says; estimates of the wrong length
    are refused with ValueError; ``info`` is a dict of floats, ``stop`` a dict; a
    policy taken before ``tell`` is still the same policy after it (the on-line loop
    scores the last generation's champion after telling), and ``run_online`` drives
    the searcher to a champion with finite scores.

    Args:
        searcher_factory: builds a new searcher from a ``numpy.random.Generator``
            (``lambda rng: make_searcher("cma", domain, 8, rng)``); all its randomness
            must come from that generator.
        domain: a domain object or a registered name (:func:`evalloc.domains.get_domain`)
            whose sizes the searcher's policies fit.
        generations: generations of the determinism check.

    Raises:
        ContractError: at the first check that fails, saying what broke and how to see it.
    """
    domain = get_domain(domain) if isinstance(domain, str) else domain
    starts = domain.draw_starts(np.random.default_rng(12), 2)
    s = _make(searcher_factory, 0)
    first = _ask(s, "ask()")
    k = len(first)
    scores = _scores(s, first, domain, starts)
    again = _ask(s, "a second ask() before tell")
    if len(again) != k or _scores(s, again, domain, starts) != scores:
        raise _fail(
            f"{type(s).__name__}.ask() gave different candidates the second time, before any "
            "tell; ask must give the same candidates until tell",
            "s = factory(np.random.default_rng(0))\na, b = s.ask(), s.ask()\n"
            "compare [domain.episode(s.policy(c), start) for c in a] with b's",
        )
    _refuses_wrong_length(s, k)
    s.tell(estimates_of(np.arange(k, dtype=float), np.ones(k)))
    if _scores(s, first, domain, starts) != scores:
        raise _fail(
            f"{type(s).__name__}: the policies of the first generation changed after tell; a "
            "candidate's policy must stay what it was (the loop scores the champion after tell)",
            "s = factory(rng); cs = s.ask(); p = [s.policy(c) for c in cs]\n"
            "s.tell(estimates); compare domain.episode(p[i], start) before and after",
        )
    _check_types(s)
    _check_determinism(searcher_factory, domain, starts, generations)
    _check_unevaluated_ranked_last(searcher_factory, domain, starts, k)
    _check_champion(searcher_factory, domain, k)


def _make(factory: SearcherFactory, seed: int) -> Any:
    s = factory(np.random.default_rng(seed))
    missing = [m for m in ("ask", "tell", "policy") if not callable(getattr(s, m, None))]
    if missing:
        raise _fail(
            f"the factory built {s!r}, which has no {', '.join(missing)}; a searcher needs "
            "ask(), tell(estimates) and policy(candidate)",
            "s = factory(np.random.default_rng(0)); print(dir(s))",
        )
    return s


def _ask(s: Any, what: str) -> list[Any]:
    candidates = s.ask()
    if not isinstance(candidates, (list, tuple)) or len(candidates) == 0:
        raise _fail(
            f"{type(s).__name__}: {what} returned {candidates!r}; it must be a non-empty list "
            "of candidates",
            "s = factory(np.random.default_rng(0)); print(s.ask())",
        )
    return list(candidates)


def _scores(s: Any, candidates: list[Any], domain: Any, starts: Any) -> list[tuple[float, int]]:
    out = []
    for i, c in enumerate(candidates):
        policy = s.policy(c)
        for start in starts:
            try:
                ret, length = domain.episode(policy, start)
            except Exception as err:
                raise _fail(
                    f"the policy of candidate {i} of {type(s).__name__} does not run in "
                    f"{domain.name}: {type(err).__name__}: {err}",
                    "s = factory(np.random.default_rng(0)); c = s.ask()[0]\n"
                    "start = domain.draw_starts(np.random.default_rng(0), 1)[0]\n"
                    "domain.episode(s.policy(c), start)",
                ) from None
            if not math.isfinite(ret):
                raise _fail(
                    f"the policy of candidate {i} returned {ret} in {domain.name}",
                    "domain.episode(s.policy(s.ask()[i]), start)",
                )
            out.append((float(ret), int(length)))
    return out


def _refuses_wrong_length(s: Any, k: int) -> None:
    try:
        s.tell(estimates_of(np.zeros(k + 1), np.ones(k + 1)))
    except ValueError:
        return
    except Exception as err:
        raise _fail(
            f"{type(s).__name__}.tell with estimates of {k + 1} candidates for {k} asked raised "
            f"{type(err).__name__}: {err}; it must raise ValueError saying what it needs",
            "s = factory(rng); s.ask(); s.tell(estimates_of(np.zeros(k + 1), np.ones(k + 1)))",
        ) from None
    raise _fail(
        f"{type(s).__name__}.tell accepted estimates of {k + 1} candidates for the {k} asked; "
        "it must raise ValueError",
        "s = factory(rng); s.ask(); s.tell(estimates_of(np.zeros(k + 1), np.ones(k + 1)))",
    )


def _check_types(s: Any) -> None:
    info = s.info() if callable(getattr(s, "info", None)) else {}
    if not isinstance(info, dict) or not all(
        isinstance(key, str) and isinstance(v, float) for key, v in info.items()
    ):
        raise _fail(
            f"{type(s).__name__}.info() returned {info!r}; it must be a dict of str to float",
            "s = factory(rng); s.ask(); s.tell(estimates); print(s.info())",
        )
    stop = s.stop() if callable(getattr(s, "stop", None)) else {}
    if not isinstance(stop, dict):
        raise _fail(
            f"{type(s).__name__}.stop() returned {stop!r}; it must be a dict (empty while no "
            "termination condition holds)",
            "s = factory(rng); s.ask(); s.tell(estimates); print(s.stop())",
        )


def _generations(factory: SearcherFactory, seed: int, domain: Any, starts: Any, n: int) -> list:
    s = _make(factory, seed)
    out = []
    for g in range(n):
        candidates = _ask(s, f"ask() of generation {g}")
        k = len(candidates)
        out.append(_scores(s, candidates, domain, starts))
        s.tell(estimates_of(np.linspace(-3.0, 3.0, k) * (g + 1), np.ones(k)))
    return out


def _check_determinism(factory: SearcherFactory, domain: Any, starts: Any, n: int) -> None:
    a = _generations(factory, 5, domain, starts, n)
    b = _generations(factory, 5, domain, starts, n)
    for g, (x, y) in enumerate(zip(a, b, strict=True)):
        if x != y:
            raise _fail(
                f"two searchers built from generators of one seed differ in generation {g}; "
                "all randomness must come from the generator given to the factory",
                "for two s = factory(np.random.default_rng(5)): ask, score, tell "
                f"{n} times with the same estimates, compare the policies' returns",
            )


def _check_unevaluated_ranked_last(
    factory: SearcherFactory, domain: Any, starts: Any, k: int
) -> None:
    mean = np.linspace(-50.0, -10.0, k)
    count = np.ones(k, dtype=np.int64)
    unevaluated_mean = mean.copy()
    unevaluated_mean[-1] = 1e9  # the best, if a searcher read a mean it must not
    unevaluated_count = count.copy()
    unevaluated_count[-1] = 0
    worst = mean.copy()
    worst[-1] = mean.min() - 1.0

    def next_generation(estimates: Estimates) -> list:
        s = _make(factory, 7)
        s.ask()
        s.tell(estimates)
        return _scores(s, _ask(s, "ask() after tell"), domain, starts)

    if next_generation(estimates_of(unevaluated_mean, unevaluated_count)) != next_generation(
        estimates_of(worst, count)
    ):
        raise _fail(
            "telling a candidate as unevaluated (count 0, any mean) moved the search "
            "differently from telling it as the worst; candidates with no episode must "
            "rank below every evaluated one (evalloc.searchers.ranked_fitness does this)",
            "compare the generation after tell(estimates with count[-1] = 0, mean[-1] = 1e9)\n"
            "with the one after tell(estimates with mean[-1] below every other)",
        )


def _check_champion(factory: SearcherFactory, domain: Any, k: int) -> None:
    s = _make(factory, 0)
    try:
        record = run_online(s, Uniform(), domain, 2, 2 * k, seed=1, champion_episodes=3)
    except ContractError:
        raise
    except Exception as err:
        raise _fail(
            f"evalloc.runtime.run_online could not drive {type(s).__name__}: "
            f"{type(err).__name__}: {err}",
            f"run_online(factory(np.random.default_rng(0)), Uniform(), domain, 2, {2 * k}, "
            "seed=1, champion_episodes=3)",
        ) from None
    if record.champion_returns.shape != (3,) or not np.all(np.isfinite(record.champion_returns)):
        raise _fail(
            f"the champion of {type(s).__name__} scored {record.champion_returns} over 3 "
            "episodes; it must have 3 finite returns",
            "record = run_online(...); print(record.champion_returns)",
        )
    champion = getattr(s, "champion_policy", None)
    if callable(champion):
        start = domain.draw_starts(np.random.default_rng(0), 1)[0]
        ret, _ = domain.episode(champion(), start)
        if not math.isfinite(ret):
            raise _fail(
                f"{type(s).__name__}.champion_policy() returned {ret} in {domain.name}",
                "domain.episode(s.champion_policy(), start)",
            )
