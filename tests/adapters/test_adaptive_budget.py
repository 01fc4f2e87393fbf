"""The adaptive budget inside loops that others own: the pycma pattern (run_generation),
DEAP, EvoTorch and neat-python each spend exactly the total, generation by generation,
as the budget's rule decides."""

from __future__ import annotations

import numpy as np
import pytest

from evalloc.adapters import run_generation
from evalloc.allocators import make_allocator
from evalloc.domains import get_domain
from evalloc.networks import linear_n_params, linear_network
from evalloc.runtime.budget import AdaptiveBudget
from evalloc.searchers import ranked_fitness


def test_the_pycma_pattern_asks_the_budget_when_to_end_each_generation():
    cma = pytest.importorskip("cma")
    domain = get_domain("mountain-car")
    n_in, n_out = domain.n_inputs, domain.n_outputs
    es = cma.CMAEvolutionStrategy(
        np.zeros(linear_n_params(n_in, n_out)), 1.0, {"popsize": 10, "seed": 1, "verbose": -9}
    )
    allocator_rng, episode_rng = np.random.default_rng(0).spawn(2)
    budget = AdaptiveBudget(total_episodes=1_205, cap=200)
    alloc = make_allocator("ie")
    lengths = []
    while not budget.exhausted:
        X = es.ask()
        nets = [linear_network(x, n_in, n_out) for x in X]
        estimates, returns = run_generation(
            alloc,
            nets,
            domain,
            budget,
            allocator_rng,
            starts=lambda n: domain.draw_starts(episode_rng, n),
        )
        assert returns.shape == (estimates.count.sum(),)
        es.tell(X, list(-ranked_fitness(estimates.mean, estimates.count)))
        lengths.append(returns.shape[0])
    assert sum(lengths) == 1_205 == budget.spent
    assert min(lengths[:-1]) >= 10 and max(lengths[:-1]) <= 200
    with pytest.raises(ValueError, match="give starts as a function"):
        run_generation(
            alloc, nets, domain, AdaptiveBudget(100, 50), allocator_rng, starts=np.zeros((50, 2))
        )


def test_deap_evaluate_population_takes_the_budget():
    pytest.importorskip("deap")
    from deap import base, creator

    from evalloc.adapters.deap import evaluate_population

    if not hasattr(creator, "BudgetFitnessMax"):
        creator.create("BudgetFitnessMax", base.Fitness, weights=(1.0,))
        creator.create("BudgetIndividual", list, fitness=creator.BudgetFitnessMax)
    domain = get_domain("scheduling")
    rng = np.random.default_rng(3)
    dim = linear_n_params(domain.n_inputs, domain.n_outputs)
    budget = AdaptiveBudget(total_episodes=400, cap=80)
    spent = 0
    while not budget.exhausted:
        population = [creator.BudgetIndividual(rng.normal(size=dim)) for _ in range(8)]
        _, returns = evaluate_population(
            population,
            lambda net, start: domain.episode(net, start)[0],
            make_allocator("thompson"),
            budget,
            rng,
            starts=lambda n: domain.draw_starts(rng, n),
            to_policy=lambda ind: linear_network(np.asarray(ind), domain.n_inputs, 16),
        )
        assert all(np.isfinite(ind.fitness.values[0]) for ind in population)
        spent += returns.shape[0]
    assert spent == 400


def test_evotorch_problem_takes_the_budget():
    pytest.importorskip("evotorch")
    from evotorch.algorithms import SNES

    from evalloc.adapters.evotorch import AllocatedProblem

    domain = get_domain("mountain-car")
    budget = AdaptiveBudget(total_episodes=300, cap=60)
    problem = AllocatedProblem(domain, make_allocator("ie"), budget, np.random.default_rng(0))
    searcher = SNES(problem, popsize=6, stdev_init=1.0)
    while not budget.exhausted:
        searcher.step()
    assert sum(h.shape[0] for h in problem.history) == 300


def test_neat_python_eval_genomes_takes_the_budget(tmp_path):
    neat = pytest.importorskip("neat")
    from test_neat_python import make_config

    from evalloc.adapters.neat_python import make_eval_genomes

    domain = get_domain("mountain-car")
    config = make_config(tmp_path, pop_size=10)
    budget = AdaptiveBudget(total_episodes=500, cap=100)
    eval_genomes = make_eval_genomes(domain, make_allocator("ie"), budget, np.random.default_rng(1))
    population = neat.Population(config)
    while not budget.exhausted:
        population.run(eval_genomes, 1)
    assert sum(h.shape[0] for h in eval_genomes.history) == 500
    assert len(eval_genomes.history) == budget.generations
