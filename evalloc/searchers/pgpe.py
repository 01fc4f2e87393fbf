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

import numpy as np
import torch

from evalloc import paper
from evalloc.core import checks
from evalloc.networks import check_layer_sizes
from evalloc.searchers.clipup import ClipUp
from evalloc.searchers.es import AntitheticSearcher

OptimizerFactory = Callable[[Iterator[torch.nn.Parameter]], torch.optim.Optimizer]
OPTIMIZERS = ("clipup", "adam")


class PGPE(AntitheticSearcher):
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

    pairs = "symmetric pairs"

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
        population = self._check_population(population)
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
        self.population = population
        params = self._take_module(n_inputs, n_outputs, self.rng, hidden, hidden_activation, module)
        if callable(optimizer):
            self.optimizer = optimizer(iter(params))
        elif optimizer == "adam":
            self.optimizer = torch.optim.Adam(params, lr=lr)
        else:
            self.optimizer = ClipUp(params, lr=lr, momentum=momentum)
        self._start()
        self.sigma = np.full(self.n_params, sigma)
        self.sigma_gradient = np.zeros(self.n_params)

    def _step(self, perturbations: np.ndarray) -> None:
        """The gradients of mu and sigma from the centered ranks; sigma's step, capped."""
        eps = perturbations[0::2]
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

    def info(self) -> dict[str, float]:
        """The centre's norm, the last centre gradient's norm, and the mean sigma."""
        return {**super().info(), "sigma_mean": float(self.sigma.mean())}
