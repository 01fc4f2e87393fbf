"""EvoTorch 0.6: a ``Problem`` whose evaluation of a population is one on-line generation.

EvoTorch's searchers (``SNES``, ``XNES``, ``PGPE``, ``CEM``, ``CMAES``, ``GeneticAlgorithm``
...) own their loop: every ``searcher.step()`` samples a ``SolutionBatch`` and calls
``problem.evaluate(batch)``. :class:`AllocatedProblem` is an ``evotorch.Problem`` whose
``_evaluate_batch`` spends one generation's episodes over the batch as an allocator
chooses, episode by episode (Whiteson and Stone 2006, section 3), and hands back each
solution's estimated mean return as its evaluation, unevaluated solutions ranked below
every evaluated one (:func:`evalloc.searchers.base.ranked_fitness`). The searcher is
EvoTorch's, unchanged::

    problem = AllocatedProblem(get_domain("mountain-car"), IntervalEstimation(), 400, rng)
    searcher = evotorch.algorithms.SNES(problem, stdev_init=1.0, popsize=20)
    searcher.run(15)
    problem.online_mean_return          # the reward accrued while learning

EvoTorch's own way to evaluate a noisy solution is a fixed number of episodes each
(``GymNE(num_episodes=k)``): uniform allocation with a budget of ``k`` episodes per
solution is exactly that (tests/adapters/test_evotorch.py). EvoTorch imports Ray and
torch, so ``import evalloc`` does not import this module; import it explicitly.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import evotorch
import numpy as np
import torch

from evalloc.adapters.generation import run_generation
from evalloc.allocators.base import Estimates, EvaluationAllocator
from evalloc.core import checks
from evalloc.networks import linear_n_params, linear_network
from evalloc.runtime.budget import AdaptiveBudget
from evalloc.searchers.base import ranked_fitness


class AllocatedProblem(evotorch.Problem):
    """An EvoTorch problem (maximize the return) evaluated by on-line allocation.

    Args:
        domain: runs a policy per episode: ``draw_starts(rng, n)`` and
            ``episode(policy, start) -> (return, length)``; a built-in domain
            (``evalloc.domains.get_domain``, compiled kernels) or
            :class:`evalloc.domains.generic.GymDomain` (any gymnasium environment).
        allocator: chooses the solution of every episode; restarted each generation.
        episodes_per_generation: the budget of one ``problem.evaluate(batch)``, >= 1;
            or an :class:`~evalloc.runtime.budget.AdaptiveBudget`, which ends each
            generation by its rule (step the searcher while ``not budget.exhausted``).
        rng: the allocator's and the episodes' randomness, and the seed of the
            problem's own torch generator (the searcher's samples), so one generator
            decides the whole run.
        policy: ``policy(x) -> what domain.episode runs``, for a solution's (d,)
            float64 values; default a linear network
            (:func:`evalloc.networks.linear_network`) over the domain's inputs and
            outputs.
        solution_length: ``d``; required with ``policy``, else the linear network's
            ``n_outputs * (n_inputs + 1)``.
        initial_bounds: where EvoTorch samples initial solutions (or the initial
            centre of a distribution-based searcher that is given no ``center_init``).
        **problem_kwargs: further ``evotorch.Problem`` arguments (e.g. ``bounds``);
            not ``objective_sense``, ``seed``, ``num_actors`` (episodes run in this
            process, in the allocator's order) or ``vectorized``.

    Attributes:
        history: per evaluated batch, the (budget,) returns in episode order.
        estimates: per evaluated batch, the allocator's estimates, in solution order.
    """

    def __init__(
        self,
        domain: Any,
        allocator: EvaluationAllocator,
        episodes_per_generation: int | AdaptiveBudget,
        rng: np.random.Generator,
        *,
        policy: Callable[[np.ndarray], Any] | None = None,
        solution_length: int | None = None,
        initial_bounds: tuple[float, float] = (-1.0, 1.0),
        **problem_kwargs: Any,
    ) -> None:
        self.budget: int | AdaptiveBudget = (
            episodes_per_generation
            if isinstance(episodes_per_generation, AdaptiveBudget)
            else checks.integer(episodes_per_generation, "episodes_per_generation", low=1)
        )
        rng = checks.generator(rng)
        checks.instance(
            allocator, "allocator", EvaluationAllocator, "an evalloc EvaluationAllocator"
        )
        reserved = sorted(
            {"objective_sense", "objective_func", "seed", "num_actors", "vectorized"}
            & set(problem_kwargs)
        )
        if reserved:
            raise ValueError(
                f"AllocatedProblem sets {reserved} itself; allowed extra arguments are "
                "evotorch.Problem's others (bounds, dtype, device, ...)"
            )
        if policy is None:
            if solution_length is not None:
                raise ValueError("solution_length is given with policy; the default policy sets it")
            n_in, n_out = int(domain.n_inputs), int(domain.n_outputs)
            length = linear_n_params(n_in, n_out)

            def policy(x: np.ndarray) -> Any:
                return linear_network(x, n_in, n_out)

        else:
            if not callable(policy):
                raise ValueError(f"policy must be a callable x -> policy, got {policy!r}")
            if solution_length is None:
                raise ValueError("solution_length (the length of a solution) is needed with policy")
            length = checks.integer(solution_length, "solution_length", low=1)
        self.domain = domain
        self.allocator = allocator
        self.to_policy = policy
        # Separate streams, so allocators run with the same rng meet the same episodes
        # and the searcher samples the same first population.
        self.allocator_rng, self.episode_rng, torch_seq = rng.spawn(3)
        self.history: list[np.ndarray] = []
        self.estimates: list[Estimates] = []
        problem_kwargs.setdefault("dtype", torch.float64)
        super().__init__(
            "max",
            solution_length=length,
            initial_bounds=initial_bounds,
            seed=int(torch_seq.integers(2**63 - 1)),
            **problem_kwargs,
        )

    def _evaluate_batch(self, batch: evotorch.SolutionBatch) -> None:
        """One generation: the allocator spends the budget over ``batch``'s solutions."""
        values = batch.values.detach().cpu().numpy().astype(np.float64)
        policies = [self.to_policy(x) for x in values]
        if isinstance(self.budget, AdaptiveBudget):
            starts: Any = lambda n: self.domain.draw_starts(self.episode_rng, n)  # noqa: E731
        else:
            starts = self.domain.draw_starts(self.episode_rng, self.budget)
        estimates, returns = run_generation(
            self.allocator, policies, self.domain, self.budget, self.allocator_rng, starts
        )
        fitness = ranked_fitness(estimates.mean, estimates.count)
        batch.set_evals(torch.as_tensor(fitness, dtype=batch.eval_dtype, device=batch.device))
        self.history.append(returns)
        self.estimates.append(estimates)

    @property
    def online_mean_return(self) -> float:
        """Mean return per episode over every evaluated batch so far (NaN before any)."""
        return float(np.concatenate(self.history).mean()) if self.history else float("nan")
