"""The asynchronous driver: one worker reproduces the sequential loop; every backend
runs each dispatched episode exactly once; pending picks cost little."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from evalloc.allocators.interval_estimation import IntervalEstimation
from evalloc.allocators.moss import AdaUCB
from evalloc.allocators.thompson import ThompsonSampling
from evalloc.bandits import FAMILIES, simulate
from evalloc.domains import get_domain
from evalloc.loop import run_online
from evalloc.networks import linear_n_params, linear_network
from evalloc.parallel import WorkerPool, run_async, run_online_async, simulate_parallel
from evalloc.searchers import make_searcher


def _policies(domain, k: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    n = linear_n_params(domain.n_inputs, domain.n_outputs)
    return [linear_network(rng.normal(size=n), domain.n_inputs, domain.n_outputs) for _ in range(k)]


@pytest.mark.parametrize("alloc", [IntervalEstimation, AdaUCB, ThompsonSampling])
def test_one_simulated_worker_is_the_sequential_simulation(alloc):
    pop = FAMILIES["gaussian"](np.random.default_rng(0), n_arms=20, budget=500)
    seq = simulate(alloc(), pop, np.random.default_rng(1))
    par = simulate_parallel(alloc(), pop, np.random.default_rng(1), workers=1)
    np.testing.assert_array_equal(seq.choices, par.choices)
    np.testing.assert_array_equal(seq.rewards, par.rewards)


def test_simulated_workers_keep_k_picks_pending():
    pop = FAMILIES["gaussian"](np.random.default_rng(0), n_arms=20, budget=500)
    seen = []

    class Spy(IntervalEstimation):
        def _choose_after_warm_up(self, rng):
            seen.append(self._stats.n_pending)
            return super()._choose_after_warm_up(rng)

    res = simulate_parallel(Spy(), pop, np.random.default_rng(1), workers=8)
    assert res.choices.shape == (500,) and set(seen) == {7}
    a = simulate_parallel(AdaUCB(), pop, np.random.default_rng(1), workers=8)
    b = simulate_parallel(AdaUCB(), pop, np.random.default_rng(1), workers=8)
    np.testing.assert_array_equal(a.choices, b.choices)  # deterministic completion order


@pytest.mark.parametrize("backend", ["simulated", "threads", "processes"])
def test_every_dispatched_episode_runs_once_with_its_start(backend):
    domain = get_domain("mountain-car")
    policies = _policies(domain, 6, 0)
    res = run_async(
        policies,
        AdaUCB(),
        domain,
        budget=40,
        workers=3,
        backend=backend,
        rng=np.random.default_rng(0),
        episode_rng=np.random.default_rng(1),
    )
    np.testing.assert_array_equal(np.sort(res.episodes), np.arange(40))
    assert set(res.workers.tolist()) <= {0, 1, 2}
    starts = domain.draw_starts(np.random.default_rng(1), 40)
    for ret, i, j in zip(res.returns, res.choices, res.episodes, strict=True):
        assert ret == domain.episode(policies[i], starts[j])[0]
    np.testing.assert_array_equal(res.estimates.count, np.bincount(res.choices, minlength=6))


@pytest.mark.parametrize("backend", ["simulated", "threads"])
def test_one_worker_reproduces_run_online(backend):
    domain = get_domain("mountain-car")

    def run(parallel: bool):
        cma = make_searcher("cma", domain, population=8, rng=np.random.default_rng(3))
        kwargs = dict(generations=2, episodes_per_generation=40, seed=5, champion_episodes=5)
        if parallel:
            return run_online_async(cma, AdaUCB(), domain, workers=1, backend=backend, **kwargs)
        return run_online(cma, AdaUCB(), domain, **kwargs)

    a, b = run(False), run(True)
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.choices, b.choices)
    np.testing.assert_array_equal(a.champion_returns, b.champion_returns)


def test_a_pool_serves_several_generations():
    domain = get_domain("mountain-car")
    with WorkerPool(domain, 2, "threads") as pool:
        for g in range(2):
            res = run_async(_policies(domain, 4, g), AdaUCB(), domain, 20, 2, pool=pool)
            assert res.returns.shape == (20,)


def test_a_non_finite_return_names_the_candidate():
    class Broken:
        n_inputs, n_outputs, name = 1, 1, "broken"

        def draw_starts(self, rng, n):
            return np.zeros(n)

        def episode(self, policy, start):
            return (float("nan"), 1)

    with pytest.raises(ValueError, match=r"candidate \d+\) returned nan"):
        run_async([0, 1], AdaUCB(), Broken(), 5, 2, backend="threads")


@pytest.mark.parametrize("workers, backend", [(0, "threads"), (2.5, "threads"), (2, "mpi")])
def test_bad_pool_arguments_are_rejected(workers, backend):
    with pytest.raises(ValueError, match=r"workers|backend"):
        WorkerPool(get_domain("mountain-car"), workers, backend)


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
def test_ray_actors_run_every_episode_once():
    import ray

    domain = get_domain("mountain-car")
    policies = _policies(domain, 4, 1)
    try:
        res = run_async(policies, AdaUCB(), domain, 24, 2, backend="ray")
    finally:
        ray.shutdown()
    np.testing.assert_array_equal(np.sort(res.episodes), np.arange(24))
    starts = domain.draw_starts(np.random.default_rng(1), 24)
    for ret, i, j in zip(res.returns, res.choices, res.episodes, strict=True):
        assert ret == domain.episode(policies[i], starts[j])[0]


@pytest.mark.slow
@pytest.mark.parametrize("family", ["gaussian", "heavy-tailed"])
def test_pending_picks_cost_little_reward(family):
    """k = 8 and k = 64 simulated workers against sequential selection, paired."""
    seq, par8, par64, uniform = [], [], [], []
    for seed in range(12):
        pop = FAMILIES[family](np.random.default_rng(seed))
        seq.append(simulate(AdaUCB(), pop, np.random.default_rng(seed)).total_reward)
        for k, out in ((8, par8), (64, par64)):
            res = simulate_parallel(AdaUCB(), pop, np.random.default_rng(seed), workers=k)
            out.append(res.total_reward)
        uniform.append(pop.rewards.mean(axis=1).mean() * pop.max_pulls)
    gain = np.mean(seq) - np.mean(uniform)  # what allocation earns over uniform
    assert np.mean(seq) - np.mean(par8) < 0.02 * gain
    assert np.mean(seq) - np.mean(par64) < 0.10 * gain
