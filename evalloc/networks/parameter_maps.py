"""Fixed-topology policies from flat parameter vectors: linear maps and dense MLPs.

CMA-ES, the evolution strategy and PGPE search over a vector; :func:`linear_network`
and :func:`mlp_network` lay it out as a :class:`~evalloc.networks.network.Network`, in
the order a torch ``nn.Sequential`` of ``Linear`` layers flattens to, so that the domain
kernels run it in compiled code.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from evalloc.core import checks
from evalloc.networks.forward import ACTIVATIONS, IDENTITY
from evalloc.networks.network import Network


def check_layer_sizes(
    n_inputs: int, n_outputs: int, hidden: Sequence[int] | int
) -> tuple[int, ...]:
    """Validate the sizes of a fixed-topology policy; return ``hidden`` as a tuple.

    One integer is one hidden layer (``--searcher-param hidden=16`` gives one).

    Raises:
        ValueError: for sizes that are not positive integers.
    """
    checks.integer(n_inputs, "n_inputs", low=1)
    checks.integer(n_outputs, "n_outputs", low=1)
    sizes: Any = hidden
    if isinstance(hidden, (int, np.integer)) and not isinstance(hidden, bool):
        sizes = (hidden,)
    if (
        isinstance(sizes, (str, bytes))
        or not isinstance(sizes, Iterable)
        or any(isinstance(h, bool) or not isinstance(h, (int, np.integer)) or h < 1 for h in sizes)
    ):
        raise ValueError(
            "hidden must list positive layer sizes, e.g. (16,) or (16, 8) (on the command "
            f"line hidden=16 or hidden=16,8; () for a linear policy), got {hidden!r}"
        )
    return tuple(int(h) for h in sizes)


def linear_n_params(n_inputs: int, n_outputs: int) -> int:
    """Length of the parameter vector of :func:`linear_network`."""
    return n_outputs * (n_inputs + 1)


def linear_network(params: np.ndarray, n_inputs: int, n_outputs: int) -> Network:
    """A linear policy ``W x + b`` from a flat parameter vector.

    ``params`` is ``W`` (``n_outputs x n_inputs``, row-major) followed by ``b``.
    """
    return mlp_network(params, n_inputs, (), n_outputs)


def mlp_n_params(n_inputs: int, hidden: Sequence[int], n_outputs: int) -> int:
    """Length of the parameter vector of :func:`mlp_network`."""
    sizes = [n_inputs, *hidden, n_outputs]
    return sum(sizes[i + 1] * (sizes[i] + 1) for i in range(len(sizes) - 1))


def mlp_network(
    params: np.ndarray,
    n_inputs: int,
    hidden: Sequence[int],
    n_outputs: int,
    hidden_activation: str = "tanh",
) -> Network:
    """A dense MLP with identity outputs from a flat parameter vector.

    The vector holds, layer by layer, the weight matrix (``fan_out x fan_in``,
    row-major, as ``torch.nn.Linear.weight``) followed by the bias vector, so a torch
    ``nn.Sequential`` of ``Linear`` layers flattens onto it directly.
    """
    params = np.asarray(params, dtype=np.float64).ravel()
    expected = mlp_n_params(n_inputs, hidden, n_outputs)
    if params.shape[0] != expected:
        raise ValueError(
            f"an MLP {n_inputs}-{'-'.join(map(str, hidden)) or '0'}-{n_outputs} has "
            f"{expected} parameters, got a vector of {params.shape[0]}"
        )
    if hidden_activation not in ACTIVATIONS:
        raise ValueError(f"hidden_activation must be one of {sorted(ACTIVATIONS)}")
    sizes = [n_inputs, *hidden, n_outputs]
    # Node numbering: inputs, outputs, then hidden layers in order (as from_edges does).
    layer_start = [0]
    next_id = n_inputs + n_outputs
    for h in hidden:
        layer_start.append(next_id)
        next_id += h
    layer_start.append(n_inputs)
    n_nodes = next_id
    order: list[int] = []
    conn_ptr = [0]
    sources: list[np.ndarray] = []
    weights: list[np.ndarray] = []
    bias = np.zeros(n_nodes)
    activation = np.full(n_nodes, IDENTITY, dtype=np.int64)
    offset = 0
    for layer in range(len(sizes) - 1):
        fan_in, fan_out = sizes[layer], sizes[layer + 1]
        w = params[offset : offset + fan_in * fan_out].reshape(fan_out, fan_in)
        offset += fan_in * fan_out
        b = params[offset : offset + fan_out]
        offset += fan_out
        src = np.arange(layer_start[layer], layer_start[layer] + fan_in, dtype=np.int64)
        is_output = layer == len(sizes) - 2
        for r in range(fan_out):
            node = layer_start[layer + 1] + r
            order.append(node)
            sources.append(src)
            weights.append(w[r])
            conn_ptr.append(conn_ptr[-1] + fan_in)
            bias[node] = b[r]
            if not is_output:
                activation[node] = ACTIVATIONS[hidden_activation]
    return Network(
        n_inputs=n_inputs,
        order=np.asarray(order, dtype=np.int64),
        conn_ptr=np.asarray(conn_ptr, dtype=np.int64),
        sources=np.concatenate(sources) if sources else np.zeros(0, dtype=np.int64),
        weights=np.concatenate(weights) if weights else np.zeros(0),
        bias=bias,
        activation=activation,
        outputs=np.arange(n_inputs, n_inputs + n_outputs, dtype=np.int64),
    )
