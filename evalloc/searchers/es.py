"""An evolution strategy of antithetic parameter perturbations, stepped by torch.optim.

The natural-evolution-strategy gradient of Salimans et al. 2017 ("Evolution
Strategies as a Scalable Alternative to Reinforcement Learning"): each generation
perturbs the flattened parameters ``theta`` of a torch policy with Gaussian noise in
antithetic pairs ``theta + sigma * eps`` and ``theta - sigma * eps``, replaces the
fitness estimates by centered ranks, and estimates the gradient of the expected
fitness as ``sum_i u_i eps_i / (n sigma)``. The estimate is handed to a
``torch.optim`` optimizer (Adam by default), which takes the step; the policy-gradient
flavour the paper's future work asks about (Whiteson and Stone 2006, section 6).

Policies: a linear layer or an ``nn.Sequential`` of ``Linear`` layers with ``Tanh``,
``ReLU`` or ``Identity`` between them maps onto :func:`evalloc.networks.mlp_network`
(the compiled fast path of the built-in domains); any other module runs as a callable
through the general path (:class:`evalloc.domains.generic.GymDomain`).

:class:`AntitheticSearcher` is what this strategy and PGPE (:mod:`evalloc.searchers.pgpe`)
share: the policy module, the paired perturbations (``ask``), the checks and centered
ranks of ``tell``, the policies and the champion; each says only how it steps.

torch is imported here only, so importing evalloc does not need it.
"""

from __future__ import annotations

import copy
import itertools
from abc import abstractmethod
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import torch

from evalloc import paper
from evalloc.core import checks
from evalloc.core.records import Estimates
from evalloc.networks import Network, check_layer_sizes, mlp_network
from evalloc.policies import TorchModulePolicy
from evalloc.searchers.base import Searcher, ranked_fitness

# torch hidden-layer activations the compiled Network computes identically.
_FAST_ACTIVATIONS: dict[type, str] = {
    torch.nn.Tanh: "tanh",
    torch.nn.ReLU: "relu",
    torch.nn.Identity: "identity",
}


def network_layout(module: torch.nn.Module) -> tuple[int, tuple[int, ...], int, str] | None:
    """How a torch module maps onto :func:`~evalloc.networks.mlp_network`, if it does.

    Returns:
        ``(n_inputs, hidden, n_outputs, hidden_activation)`` for a biased ``Linear`` or
        an ``nn.Sequential`` of biased ``Linear`` layers separated by one shared
        activation among ``Tanh``, ``ReLU`` and ``Identity``; ``None`` otherwise.
        Such a module's ``parameters_to_vector`` is exactly the ``mlp_network``
        parameter vector (weights row-major, then biases, layer by layer).
    """
    layers = list(module) if isinstance(module, torch.nn.Sequential) else [module]
    linears = [m for m in layers[0::2] if isinstance(m, torch.nn.Linear) and m.bias is not None]
    kinds = {_FAST_ACTIVATIONS.get(type(m), "") for m in layers[1::2]}
    if len(layers) % 2 == 0 or len(linears) != len(layers[0::2]) or "" in kinds or len(kinds) > 1:
        return None
    if any(a.out_features != b.in_features for a, b in itertools.pairwise(linears)):
        return None
    hidden = tuple(int(m.out_features) for m in linears[:-1])
    activation = kinds.pop() if kinds else "tanh"  # a single Linear has none
    return int(linears[0].in_features), hidden, int(linears[-1].out_features), activation


def _init_parameters(module: torch.nn.Module, rng: np.random.Generator) -> None:
    """Initialize a default policy from ``rng`` (not torch's global generator).

    A linear policy starts at zero, as CMA-ES does; hidden layers get weights
    ``N(0, 1 / fan_in)`` so that their units differ, and zero biases.
    """
    linears = [m for m in module.modules() if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for k, layer in enumerate(linears):
            is_output = k == len(linears) - 1
            fan_out, fan_in = layer.weight.shape
            w = np.zeros((fan_out, fan_in))
            if not is_output:
                w = rng.standard_normal((fan_out, fan_in)) / np.sqrt(fan_in)
            layer.weight.copy_(torch.from_numpy(w))
            layer.bias.zero_()


def default_policy_module(
    n_inputs: int, hidden: Sequence[int], n_outputs: int, hidden_activation: str = "tanh"
) -> torch.nn.Module:
    """A float64 ``Linear`` (no hidden layers) or ``nn.Sequential`` MLP, uninitialized."""
    activation = {v: k for k, v in _FAST_ACTIVATIONS.items()}.get(hidden_activation)
    if activation is None:
        raise ValueError(
            f"hidden_activation must be one of {sorted(_FAST_ACTIVATIONS.values())} for the "
            f"torch policy, got {hidden_activation!r}"
        )
    sizes = [n_inputs, *hidden, n_outputs]
    layers: list[torch.nn.Module] = []
    for k in range(len(sizes) - 1):
        # skip_init: initialized from the numpy generator instead of torch's global one.
        layers.append(
            torch.nn.utils.skip_init(torch.nn.Linear, sizes[k], sizes[k + 1], dtype=torch.float64)
        )
        if k < len(sizes) - 2:
            layers.append(activation())
    return layers[0] if len(layers) == 1 else torch.nn.Sequential(*layers)


OptimizerFactory = Callable[[Iterator[torch.nn.Parameter]], torch.optim.Optimizer]


def read_parameters(module: torch.nn.Module) -> np.ndarray:
    """The module's parameters as one float64 vector (torch's order)."""
    flat = torch.nn.utils.parameters_to_vector(module.parameters())
    return flat.detach().cpu().numpy().astype(np.float64)


def ascend(module: torch.nn.Module, optimizer: torch.optim.Optimizer, gradient: np.ndarray) -> None:
    """One optimizer step up ``gradient``: torch minimizes, so it is handed ``-gradient``
    as the loss gradient, parameter by parameter in torch's order."""
    offset = 0
    for p in module.parameters():
        n = p.numel()
        g = torch.from_numpy(-gradient[offset : offset + n]).reshape(p.shape)
        p.grad = g.to(dtype=p.dtype, device=p.device)
        offset += n
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)


def parameter_policy(
    module: torch.nn.Module,
    layout: tuple[int, tuple[int, ...], int, str] | None,
    candidate: np.ndarray,
) -> Network | TorchModulePolicy:
    """The policy of a parameter vector: a compiled network when the module maps onto
    one (``layout``, :func:`network_layout`), else a torch callable on a copy."""
    if layout is not None:
        n_in, hidden, n_out, activation = layout
        return mlp_network(candidate, n_in, hidden, n_out, activation)
    module = copy.deepcopy(module)
    with torch.no_grad():
        like = next(module.parameters())
        flat = torch.as_tensor(candidate, dtype=like.dtype, device=like.device)
        torch.nn.utils.vector_to_parameters(flat, module.parameters())
    return TorchModulePolicy(module)


class AntitheticSearcher(Searcher):
    """What the evolution strategy and PGPE share: a torch policy whose flattened
    parameters ``theta`` are searched by perturbations in exact-negative pairs.

    ``ask`` draws ``K / 2`` directions ``sigma * eps`` (``sigma`` a scalar or one per
    parameter) and returns ``theta + d`` and ``theta - d`` as candidates ``2k`` and
    ``2k + 1``; ``tell`` checks the estimates, turns them into centered ranks
    :attr:`utility` (ties, such as unevaluated candidates, share their average rank),
    lets the subclass's :meth:`_step` set :attr:`gradient` (and whatever else it
    adapts), and has the optimizer ascend it. Policies are compiled networks when the
    module maps onto one (:func:`network_layout`), else torch callables.

    Subclasses validate their own arguments, then call :meth:`_take_module` and, once
    their optimizer exists, :meth:`_start`; they implement :meth:`_step`.
    """

    #: What the population's pairs are called in messages.
    pairs: str = "antithetic pairs"
    sigma: Any  # float, or (d,) float64: the scale of the directions
    optimizer: torch.optim.Optimizer
    population: int  # K, even
    rng: np.random.Generator  # the only source of randomness
    utility: np.ndarray  # (K,) the last tell's centered ranks, in [-0.5, 0.5]
    gradient: np.ndarray  # (d,) what _step set from them, ascended by the optimizer

    def _check_population(self, population: Any) -> int:
        population = checks.integer(population, "population", low=2, why=self.pairs)
        if population % 2:
            raise ValueError(
                f"population must be an even integer >= 2 ({self.pairs}), got {population}"
            )
        return population

    def _take_module(
        self,
        n_inputs: int,
        n_outputs: int,
        rng: np.random.Generator,
        hidden: tuple[int, ...],
        hidden_activation: str,
        module: torch.nn.Module | None,
    ) -> list[torch.nn.Parameter]:
        """Adopt ``module`` (or build the default policy, initialised from ``rng``),
        check that it fits the domain, and return its parameters for the optimizer."""
        self.n_inputs, self.n_outputs = int(n_inputs), int(n_outputs)
        if module is None:
            module = default_policy_module(n_inputs, hidden, n_outputs, hidden_activation)
            _init_parameters(module, rng)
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
        return list(module.parameters())

    def _start(self) -> None:
        """The search state before the first generation (the optimizer exists)."""
        self.theta = read_parameters(self.module)
        self.n_params = self.theta.shape[0]
        self.previous_theta = self.theta.copy()
        self.perturbations: np.ndarray | None = None
        self.utility = np.zeros(self.population)
        self.gradient = np.zeros(self.n_params)
        self._candidates: list[np.ndarray] | None = None

    def ask(self) -> list[np.ndarray]:
        """This generation's ``theta + d_k`` and ``theta - d_k`` (candidates 2k, 2k + 1)."""
        if self._candidates is None:
            directions = self.sigma * self.rng.standard_normal(
                (self.population // 2, self.n_params)
            )
            noise = np.empty((self.population, self.n_params))
            noise[0::2] = directions
            noise[1::2] = -directions  # exact negatives
            self.previous_theta = self.theta.copy()
            self.perturbations = noise
            self._candidates = list(self.theta + noise)
        return self._candidates

    def tell(self, estimates: Estimates) -> None:
        """Centered ranks of the estimates, then the subclass's step and the optimizer's.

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
        # Centered ranks in [-0.5, 0.5] (Salimans et al. 2017, section 2.2; Toklu et al.
        # 2020); ties, such as the unevaluated candidates, share their average rank.
        from scipy.stats import rankdata  # here: scipy.stats takes about 0.6 s to import

        self.utility = (rankdata(fitness) - 1.0) / (k - 1) - 0.5
        self._step(self.perturbations)
        ascend(self.module, self.optimizer, self.gradient)
        self.theta = read_parameters(self.module)
        self._candidates = None
        self.perturbations = None

    @abstractmethod
    def _step(self, perturbations: np.ndarray) -> None:
        """Set :attr:`gradient` (of the fitness, to ascend) from :attr:`utility` and the
        asked generation's (K, d) ``perturbations``; adapt anything else."""

    def policy(self, candidate: np.ndarray) -> Network | TorchModulePolicy:
        """A compiled network when the module maps onto one, else a torch callable."""
        return parameter_policy(self.module, self.layout, candidate)

    def info(self) -> dict[str, float]:
        """The norms of the centre and of the last gradient estimate."""
        return {
            "theta_norm": float(np.linalg.norm(self.theta)),
            "gradient_norm": float(np.linalg.norm(self.gradient)),
        }

    def champion_policy(self) -> Any:
        """The policy of the current centre ``theta`` (often better than any candidate)."""
        return self.policy(self.theta)


class EvolutionStrategy(AntitheticSearcher):
    """Antithetic-sampling ES with centered ranks and a torch optimizer step.

    Args:
        n_inputs: policy inputs (the domain's ``n_inputs``).
        n_outputs: policy outputs (the domain's ``n_outputs``).
        rng: the only source of randomness (initial weights and perturbations).
        population: candidates per generation: an even number >= 2 (antithetic
            pairs); default the paper's 100.
        sigma: perturbation scale, positive.
        learning_rate: step size of the default Adam optimizer, positive.
        hidden: hidden layer sizes of the default policy; ``()`` is linear.
        hidden_activation: ``"tanh"``, ``"relu"`` or ``"identity"``.
        module: a torch policy to use instead of the default one (its parameters
            are the starting point; it is updated in place). Modules that
            :func:`network_layout` recognises run on the compiled fast path.
        optimizer: ``f(parameters) -> torch.optim.Optimizer``; default
            ``torch.optim.Adam(parameters, lr=learning_rate)``.

    Attributes:
        perturbations: (K, d) ``sigma * eps`` of the asked generation; rows ``2k``
            and ``2k + 1`` are exact negatives.
        previous_theta: the centre the asked generation was sampled around.
        utility: (K,) the last generation's centered ranks, in candidate order.
        gradient: the last gradient estimate (of the fitness, to ascend).

    Example::

        searcher = EvolutionStrategy(domain.n_inputs, domain.n_outputs, rng, sigma=0.1)
        softmax = make_allocator("softmax", tau=50)
        record = run_online(searcher, softmax, domain, 100, 10_000, seed=0)
    """

    def __init__(
        self,
        n_inputs: int,
        n_outputs: int,
        rng: np.random.Generator,
        population: int = paper.POPULATION,
        sigma: float = 0.1,
        learning_rate: float = 0.05,
        hidden: Sequence[int] = (),
        hidden_activation: str = "tanh",
        module: torch.nn.Module | None = None,
        optimizer: OptimizerFactory | None = None,
    ) -> None:
        hidden = check_layer_sizes(n_inputs, n_outputs, hidden)
        checks.generator(rng)
        population = self._check_population(population)
        sigma = checks.real(sigma, "sigma", low=0.0, low_open=True, why="the perturbation scale")
        learning_rate = checks.real(learning_rate, "learning_rate", low=0.0, low_open=True)
        self.population, self.sigma = int(population), float(sigma)
        self.rng = rng
        params = self._take_module(n_inputs, n_outputs, rng, hidden, hidden_activation, module)
        self.optimizer = (
            optimizer(iter(params))
            if optimizer is not None
            else torch.optim.Adam(params, lr=learning_rate)
        )
        self._start()

    def _step(self, perturbations: np.ndarray) -> None:
        eps = perturbations / self.sigma
        k = self.population
        self.gradient = self.utility @ eps / (k * self.sigma)  # Salimans et al. 2017, Algorithm 1
