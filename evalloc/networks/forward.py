"""What a network computes: the activation codes and the forward pass.

:func:`forward_into` is the compiled pass the domain kernels call once per step;
:func:`forward_reference` is the same pass in plain numpy, the readable statement of it
that the tests hold the compiled one to.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

# Activation codes, one per node (np.int64 array ``activation``).
IDENTITY = 0
SIGMOID = 1  # NEAT's steepened sigmoid 1 / (1 + exp(-4.9 x)) (Stanley and Miikkulainen 2002)
TANH = 2
RELU = 3
ACTIVATIONS = {"identity": IDENTITY, "sigmoid": SIGMOID, "tanh": TANH, "relu": RELU}

SIGMOID_SLOPE = 4.9


# error_model="numpy": division by zero gives inf instead of raising. The sigmoid's
# divisor is never zero, and without the check numba would keep a raise path in the
# forward pass that costs several times the pass itself (measured: 170 vs 36 ns for a
# 20-3 network).
@numba.njit(cache=True, inline="always", error_model="numpy")
def activate(code: int, s: float) -> float:
    """A node's activation (``code`` one of :data:`ACTIVATIONS`) of its summed input ``s``;
    compiled, for kernels that evaluate nodes themselves."""
    if code == SIGMOID:
        return 1.0 / (1.0 + np.exp(-SIGMOID_SLOPE * s))
    if code == TANH:
        return np.tanh(s)
    if code == RELU:
        return s if s > 0.0 else 0.0
    return s


# inline="always": kernels call this once per step, and inlining it into their loops
# measured a quarter faster per step in scheduling than calling it.
@numba.njit(cache=True, error_model="numpy", inline="always")
def forward_into(x, values, order, conn_ptr, sources, weights, bias, activation, outputs, out):
    """Compiled forward pass: fill ``out`` with the outputs for input ``x``.

    ``values`` is scratch space of length ``n_nodes``. Callable from other numba code,
    which is how the domain kernels run a policy without returning to Python.
    """
    n_in = x.shape[0]
    for i in range(n_in):
        values[i] = x[i]
    if order.shape[0] < values.shape[0] - n_in:
        # Some node is never evaluated and keeps activation(bias). Skipped when every
        # node is in ``order`` (all constructors' networks): it would cost an exp each.
        for i in range(n_in, values.shape[0]):
            values[i] = activate(activation[i], bias[i])
    for k in range(order.shape[0]):
        node = order[k]
        s = bias[node]
        for j in range(conn_ptr[k], conn_ptr[k + 1]):
            # An unsigned index spares numba's negative-index wraparound on this gather,
            # the pass's most frequent operation (sources are valid node numbers).
            s += weights[j] * values[numba.uint64(sources[j])]
        values[node] = activate(activation[node], s)
    for o in range(outputs.shape[0]):
        out[o] = values[outputs[o]]


def forward_reference(net: Any, x: np.ndarray) -> np.ndarray:
    """Plain numpy forward pass, the readable reference for :func:`forward_into`.

    ``net`` is a :class:`~evalloc.networks.network.Network` (not imported here: the
    type's module imports this one, and the forward pass needs only its arrays).
    """
    values = np.zeros(net.n_nodes)
    values[: net.n_inputs] = x
    hidden_and_outputs = np.arange(net.n_inputs, net.n_nodes)
    values[hidden_and_outputs] = [
        _activate_reference(int(net.activation[i]), float(net.bias[i])) for i in hidden_and_outputs
    ]
    for k, node in enumerate(net.order):
        lo, hi = net.conn_ptr[k], net.conn_ptr[k + 1]
        s = net.bias[node] + np.dot(net.weights[lo:hi], values[net.sources[lo:hi]])
        values[node] = _activate_reference(int(net.activation[node]), float(s))
    return values[net.outputs]


def _activate_reference(code: int, s: float) -> float:
    if code == SIGMOID:
        return float(1.0 / (1.0 + np.exp(-SIGMOID_SLOPE * s)))
    if code == TANH:
        return float(np.tanh(s))
    if code == RELU:
        return max(s, 0.0)
    return s
