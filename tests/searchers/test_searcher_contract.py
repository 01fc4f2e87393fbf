"""The searcher contract, for every registered searcher and the ask/tell adapter.

Each member of :data:`evalloc.searchers.SEARCHERS` is driven through the same checks:
``ask`` repeats until ``tell``; policies fit the domain and run in its compiled kernel;
the same generator gives the same candidates; an unevaluated candidate never outranks
an evaluated one in what the searcher learns; bad estimates are refused; ``info`` and
``stop`` have the contract's types; the on-line loop drives it.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from evalloc.allocators import Estimates, make_allocator
from evalloc.domains import get_domain
from evalloc.networks import linear_network
from evalloc.runtime import run_online
from evalloc.searchers import SEARCHERS, AskTellSearcher, Searcher, make_searcher
from evalloc.testing import check_searcher

POPULATION = 8  # even, for the antithetic searchers


def _installed(name: str) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in SEARCHERS[name].requires)


def _asktell(domain, rng):
    import cma

    es = cma.CMAEvolutionStrategy(
        np.zeros(domain.n_inputs * domain.n_outputs + domain.n_outputs),
        0.5,
        {"popsize": POPULATION, "verbose": -9, "seed": int(rng.integers(1, 2**31))},
    )
    return AskTellSearcher(
        es, lambda x: linear_network(x, domain.n_inputs, domain.n_outputs), minimize=True
    )


MAKERS = {
    name: (lambda domain, rng, name=name: make_searcher(name, domain, POPULATION, rng))
    for name in SEARCHERS
}
MAKERS["asktell(pycma)"] = _asktell
NEEDS = {name: SEARCHERS[name].requires for name in SEARCHERS} | {"asktell(pycma)": ("cma",)}


@pytest.fixture(params=sorted(MAKERS))
def make(request):
    name = request.param
    missing = [m for m in NEEDS[name] if importlib.util.find_spec(m) is None]
    if missing:
        pytest.skip(f"{name} needs {', '.join(missing)}")
    return MAKERS[name]


def _estimates(mean, count) -> Estimates:
    mean = np.asarray(mean, dtype=np.float64)
    count = np.asarray(count, dtype=np.int64)
    nan = np.full(mean.shape, np.nan)
    return Estimates(mean=np.where(count > 0, mean, np.nan), count=count, std=nan, sem=nan)


def test_passes_the_testing_kit(make):
    """evalloc.testing.check_searcher, the kit users run on their own searchers."""
    domain = get_domain("mountain-car")
    check_searcher(lambda rng: make(domain, rng), domain)


def test_ask_repeats_until_tell_and_policies_fit_the_domain(make):
    domain = get_domain("mountain-car")
    searcher = make(domain, np.random.default_rng(0))
    assert isinstance(searcher, Searcher)
    first = searcher.ask()
    assert len(first) == POPULATION
    assert searcher.ask() is first or all(
        np.array_equal(np.ravel(a), np.ravel(b)) for a, b in zip(first, searcher.ask(), strict=True)
    )
    starts = domain.draw_starts(np.random.default_rng(1), 2)
    for candidate in first:
        ret, length = domain.episode(searcher.policy(candidate), starts[0])
        assert -2500 <= ret <= 0 and 1 <= length <= 2500
    searcher.tell(_estimates(np.arange(POPULATION, dtype=float), np.ones(POPULATION)))
    second = searcher.ask()
    assert len(second) == POPULATION
    assert second is not first


def test_the_same_generator_gives_the_same_generations(make):
    domain = get_domain("scheduling")

    def two_generations(seed):
        searcher = make(domain, np.random.default_rng(seed))
        out = []
        for g in range(2):
            candidates = searcher.ask()
            out.append([searcher.policy(c) for c in candidates])
            searcher.tell(_estimates(np.linspace(-3, 3, POPULATION) * (g + 1), np.ones(8)))
        return out

    start = domain.draw_starts(np.random.default_rng(2), 1)[0]
    a, b = two_generations(5), two_generations(5)
    for pa, pb in zip(a, b, strict=True):
        assert [domain.episode(p, start) for p in pa] == [domain.episode(p, start) for p in pb]


def test_an_unevaluated_candidate_is_learned_from_as_the_worst(make):
    """Telling a candidate as unevaluated moves the search like telling it the worst."""
    domain = get_domain("mountain-car")
    mean = np.linspace(-50.0, -10.0, POPULATION)
    unevaluated = mean.copy()
    unevaluated[-1] = 1e9  # would be the best if it were read
    count = np.ones(POPULATION, dtype=np.int64)
    count[-1] = 0
    worst = mean.copy()
    worst[-1] = mean.min() - 1.0

    def next_generation(estimates):
        searcher = make(domain, np.random.default_rng(7))
        searcher.ask()
        searcher.tell(estimates)
        start = domain.draw_starts(np.random.default_rng(3), 1)[0]
        return [domain.episode(searcher.policy(c), start) for c in searcher.ask()]

    assert next_generation(_estimates(unevaluated, count)) == next_generation(
        _estimates(worst, np.ones(POPULATION, dtype=np.int64))
    )


def test_estimates_of_the_wrong_length_are_refused(make):
    searcher = make(get_domain("mountain-car"), np.random.default_rng(0))
    searcher.ask()
    with pytest.raises(ValueError, match="estimates"):
        searcher.tell(_estimates(np.zeros(POPULATION + 1), np.ones(POPULATION + 1)))


def test_info_and_stop_have_the_contract_types(make):
    searcher = make(get_domain("mountain-car"), np.random.default_rng(0))
    searcher.ask()
    searcher.tell(_estimates(np.arange(POPULATION, dtype=float), np.ones(POPULATION)))
    info = searcher.info()
    assert isinstance(info, dict)
    assert all(isinstance(k, str) and isinstance(v, float) for k, v in info.items())
    assert isinstance(searcher.stop(), dict)


def test_the_online_loop_drives_it(make):
    domain = get_domain("mountain-car")
    searcher = make(domain, np.random.default_rng(0))
    record = run_online(searcher, make_allocator("ie"), domain, 2, 40, seed=1, champion_episodes=3)
    assert record.returns.shape == (80,) and record.champion_returns.shape == (3,)
    assert record.counts.sum(axis=1).tolist() == [40, 40]


@pytest.mark.parametrize("name", sorted(SEARCHERS))
def test_unknown_parameters_name_the_allowed_ones(name):
    if not _installed(name):
        pytest.skip(f"{name} needs {SEARCHERS[name].requires}")
    with pytest.raises(ValueError, match=rf"searcher {name!r} has no parameter bogus; allowed: "):
        make_searcher(name, get_domain("mountain-car"), 8, np.random.default_rng(0), bogus=1)


def test_make_searcher_refuses_what_is_not_a_domain_or_a_generator():
    with pytest.raises(ValueError, match="unknown searcher 'nope'; known: "):
        make_searcher("nope", get_domain("mountain-car"), 8, np.random.default_rng(0))
    with pytest.raises(ValueError, match="domain must be a domain object with n_inputs"):
        make_searcher("neat", "mountain-car", 8, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"rng must be a numpy\.random\.Generator"):
        make_searcher("neat", get_domain("mountain-car"), 8, 0)
