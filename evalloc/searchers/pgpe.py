"""PGPE: policy gradients with parameter-based exploration, stepped by ClipUp or Adam.

Sehnke, Osendorfer, Rückstieß, Graves, Peters and Schmidhuber 2010 ("Parameter-exploring
policy gradients", Neural Networks 23(4)): the search distribution over the flattened
parameters ``theta`` of a torch policy is a Gaussian with centre ``mu`` and one standard
deviation per parameter, ``sigma``. Each generation draws ``K / 2`` directions
``eps_k ~ N(0, diag(sigma^2))`` and evaluates both ends, ``mu + eps_k`` and
``mu - eps_k`` (symmetric sampling, section 2.3). With the fitness estimates replaced
by centered ranks ``u`` (Toklu et al. 2020; they sum to zero, so the reward baseline
``b`` of Sehnke et al. is zero), the gradients are, averaged over the directions::

    grad_mu    = mean_k  eps_k (u+_k - u-_k) / 2
    grad_sigma = mean_k  ((u+_k + u-_k) / 2) (eps_k^2 - sigma^2) / sigma

``mu`` follows its gradient through a ``torch.optim`` optimizer, ClipUp (Toklu,
Liskowski, Mann, Gomez and Srivastava 2020, :class:`evalloc.searchers.clipup.ClipUp`)
by default or Adam; ``sigma`` follows its own gradient by plain ascent with a learning
rate, each entry's relative change capped per generation (0.2, Toklu et al.'s setting)
so that a noisy generation cannot collapse the exploration.

Policies are those of :mod:`evalloc.searchers.es`: a linear layer or an
``nn.Sequential`` MLP of ``Tanh``/``ReLU``/``Identity`` runs as a compiled
:class:`~evalloc.networks.Network`; any other torch module runs through the general
gymnasium path. torch is imported here only.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import torch

from evalloc import paper
from evalloc.core import checks
from evalloc.core.records import Estimates
from evalloc.networks import Network, check_layer_sizes
from evalloc.policies import TorchModulePolicy
from evalloc.searchers.base import Searcher, ranked_fitness
from evalloc.searchers.clipup import ClipUp
from evalloc.searchers.es import (
    _init_parameters,
    ascend,
    default_policy_module,
    network_layout,
    parameter_policy,
    read_parameters,
)

OptimizerFactory = Callable[[Iterator[torch.nn.Parameter]], torch.optim.Optimizer]
OPTIMIZERS = ("clipup", "adam")


class PGPE(Searcher):
    """PGPE with symmetric sampling, adapted per-parameter sigma and centered ranks.

    Args:
        n_inputs: policy inputs (the domain's ``n_inputs``).
        n_outputs: policy outputs (the domain's ``n_outputs``).
        rng: the only source of randomness (initial weights and directions).
        population: candidates per generation, an even number >= 2 (``K / 2``
            symmetric pairs); default the paper's 100.
        sigma: the initial standard deviation of every parameter, positive.
        center_learning_rate: the optimizer's step size: ClipUp's ``alpha`` (the norm
            of one step, velocity capped at ``2 alpha``) or Adam's ``lr``.
        sigma_learning_rate: the step size of sigma's gradient ascent, positive.
        max_sigma_change: the largest relative change of any sigma entry in one
            generation, in (0, 1).
        optimizer: ``"clipup"`` (default), ``"adam"``, or ``f(parameters) ->
            torch.optim.Optimizer`` for the centre.
        momentum: ClipUp's momentum, in [0, 1).
        hidden: hidden layer sizes of the default policy; ``()`` is linear.
        hidden_activation: ``"tanh"``, ``"relu"`` or ``"identity"``.
        module: a torch policy to use instead of the default one (its parameters are
            the starting centre; it is updated in place).

    Attributes:
        theta: (d,) the centre ``mu``.
        sigma: (d,) the standard deviation of every parameter.
        perturbations: (K, d) the asked generation's ``+-eps``: rows ``2k`` and
            ``2k + 1`` are exact negatives.
        utility: (K,) the last generation's centered ranks, in candidate order.
        gradient: the last centre gradient (to ascend); ``sigma_gradient`` sigma's.

    Example::

        searcher = PGPE(domain.n_inputs, domain.n_outputs, rng, population=50, sigma=1.0)
        record = run_online(searcher, make_allocator("ie"), domain, 40, 2_500, seed=0)
    """

    def __init__(
        self,
        n_inputs: int,
        n_outputs: int,
        rng: np.random.Generator,
        population: int = paper.POPULATION,
        sigma: float = 0.1,
        center_learning_rate: float = 0.15,
        sigma_learning_rate: float = 0.1,
        max_sigma_change: float = 0.2,
        optimizer: str | OptimizerFactory = "clipup",
        momentum: float = 0.9,
        hidden: Sequence[int] = (),
        hidden_activation: str = "tanh",
        module: torch.nn.Module | None = None,
    ) -> None:
        hidden = check_layer_sizes(n_inputs, n_outputs, hidden)
        self.rng = checks.generator(rng)
        population = checks.integer(population, "population", low=2)
        if population % 2:
            raise ValueError(
                f"population must be an even integer >= 2 (symmetric pairs), got {population}"
            )
        sigma = checks.real(sigma, "sigma", low=0.0, low_open=True)
        lr = checks.real(center_learning_rate, "center_learning_rate", low=0.0, low_open=True)
        self.sigma_learning_rate = checks.real(
            sigma_learning_rate, "sigma_learning_rate", low=0.0, low_open=True
        )
        self.max_sigma_change = checks.real(
            max_sigma_change, "max_sigma_change", low=0.0, high=1.0, low_open=True, high_open=True
        )
        momentum = checks.real(momentum, "momentum", low=0.0, high=1.0, high_open=True)
        if not callable(optimizer):
            checks.one_of(optimizer, "optimizer", OPTIMIZERS)
        self.n_inputs, self.n_outputs = int(n_inputs), int(n_outputs)
        self.population = population
        if module is None:
            module = default_policy_module(n_inputs, hidden, n_outputs, hidden_activation)
            _init_parameters(module, self.rng)
        else:
            checks.instance(module, "module", torch.nn.Module, "a torch.nn.Module")
        self.module = module
        self.layout = network_layout(module)
        if self.layout is not None:
            n_in, _, n_out, _ = self.layout
            if (n_in, n_out) != (self.n_inputs, self.n_outputs):
                raise ValueError(
                    f"the policy module maps {n_in} inputs to {n_out} outputs, but the "
                    f"domain has {self.n_inputs} inputs and {self.n_outputs} outputs"
                )
        else:
            TorchModulePolicy(module).check_io(self.n_inputs, self.n_outputs, "this searcher")
        params = list(module.parameters())
        if callable(optimizer):
            self.optimizer = optimizer(iter(params))
        elif optimizer == "adam":
            self.optimizer = torch.optim.Adam(params, lr=lr)
        else:
            self.optimizer = ClipUp(params, lr=lr, momentum=momentum)
        self.theta = read_parameters(self.module)
        self.n_params = self.theta.shape[0]
        self.sigma = np.full(self.n_params, sigma)
        self.previous_theta = self.theta.copy()
        self.perturbations: np.ndarray | None = None
        self.utility = np.zeros(self.population)
        self.gradient = np.zeros(self.n_params)
        self.sigma_gradient = np.zeros(self.n_params)
        self._candidates: list[np.ndarray] | None = None

    def ask(self) -> list[np.ndarray]:
        """This generation's ``mu + eps_k`` and ``mu - eps_k`` (candidates 2k, 2k + 1)."""
        if self._candidates is None:
            eps = self.sigma * self.rng.standard_normal((self.population // 2, self.n_params))
            noise = np.empty((self.population, self.n_params))
            noise[0::2] = eps
            noise[1::2] = -eps  # symmetric sampling: exact negatives
            self.previous_theta = self.theta.copy()
            self.perturbations = noise
            self._candidates = list(self.theta + noise)
        return self._candidates

    def tell(self, estimates: Estimates) -> None:
        """Centered ranks -> the gradients of mu and sigma -> one step of each.

        Raises:
            RuntimeError: if :meth:`ask` has not been called since the last tell.
            ValueError: if the estimates do not cover exactly the asked candidates.
        """
        if self._candidates is None or self.perturbations is None:
            raise RuntimeError("tell() needs a generation from ask() first")
        k = self.population
        if np.shape(estimates.mean) != (k,) or np.shape(estimates.count) != (k,):
            raise ValueError(
                f"tell() needs estimates for the {k} asked candidates, got means of shape "
                f"{np.shape(estimates.mean)} and counts of shape {np.shape(estimates.count)}"
            )
        fitness = ranked_fitness(estimates.mean, estimates.count)
        # Centered ranks in [-0.5, 0.5]; ties (the unevaluated candidates) share a rank.
        from scipy.stats import rankdata  # here: scipy.stats takes about 0.6 s to import

        self.utility = (rankdata(fitness) - 1.0) / (k - 1) - 0.5
        eps = self.perturbations[0::2]
        u_plus, u_minus = self.utility[0::2], self.utility[1::2]
        # Symmetric sampling's gradients (Sehnke et al. 2010, section 2.3).
        self.gradient = (u_plus - u_minus) @ eps / (2 * eps.shape[0])
        sigma = self.sigma
        self.sigma_gradient = (  # the reward baseline is 0 under centered ranks
            ((u_plus + u_minus) / 2) @ ((eps**2 - sigma**2) / sigma) / eps.shape[0]
        )
        step = self.sigma_learning_rate * self.sigma_gradient
        bound = self.max_sigma_change * sigma
        self.sigma = sigma + np.clip(step, -bound, bound)
        ascend(self.module, self.optimizer, self.gradient)
        self.theta = read_parameters(self.module)
        self._candidates = None
        self.perturbations = None

    def policy(self, candidate: np.ndarray) -> Network | TorchModulePolicy:
        """A compiled network when the module maps onto one, else a torch callable."""
        return parameter_policy(self.module, self.layout, candidate)

    def info(self) -> dict[str, float]:
        """The centre's norm, the last centre gradient's norm, and the mean sigma."""
        return {
            "theta_norm": float(np.linalg.norm(self.theta)),
            "gradient_norm": float(np.linalg.norm(self.gradient)),
            "sigma_mean": float(self.sigma.mean()),
        }

    def champion_policy(self) -> Any:
        """The policy of the current centre ``mu`` (often better than any candidate)."""
        return self.policy(self.theta)
