"""The layout of a network's flat arrays, and the check that a given set of arrays holds one.

Nodes are numbered ``0 .. n_nodes - 1``; the first ``n_inputs`` are the inputs. Every
other node that is evaluated appears once in ``order`` (a topological order), and its
incoming connections are ``sources[conn_ptr[k]:conn_ptr[k + 1]]`` with the matching
``weights`` for the node ``order[k]``. A node's value is
``activation(bias[node] + sum(weights * values[sources]))``. ``outputs`` lists the
output nodes in action order. A node that is never evaluated (an output without
incoming connections, say) keeps the value of its activation at its bias.

:func:`checked_arrays` is what every :class:`~evalloc.networks.network.Network` runs
on construction, so that the compiled kernels never read outside the arrays.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from evalloc.core import checks
from evalloc.networks.forward import ACTIVATIONS, IDENTITY, RELU

NetworkArrays = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]
"""``(order, conn_ptr, sources, weights, bias, activation, outputs)``, as kernels take them."""


CheckedFields = tuple[
    int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]
"""``(n_inputs, order, conn_ptr, sources, weights, bias, activation, outputs)``, checked."""


def checked_arrays(
    n_inputs: Any,
    order: Any,
    conn_ptr: Any,
    sources: Any,
    weights: Any,
    bias: Any,
    activation: Any,
    outputs: Any,
) -> CheckedFields:
    """The fields of a network, checked, as C-contiguous int64/float64 arrays (no copy
    of an array that already is one).

    Integer index arrays, every index in range, ``conn_ptr`` a valid CSR offset array,
    ``order`` a topological order of distinct non-input nodes.

    Returns:
        ``(n_inputs, order, conn_ptr, sources, weights, bias, activation, outputs)``.

    Raises:
        ValueError: saying which array is wrong and what is allowed.
    """
    n_inputs = checks.integer(n_inputs, "n_inputs", low=0)
    order = _index_array(order, "order")
    conn_ptr = _index_array(conn_ptr, "conn_ptr")
    sources = _index_array(sources, "sources")
    activation = _index_array(activation, "activation")
    outputs = _index_array(outputs, "outputs")
    weights = _real_array(weights, "weights")
    bias = _real_array(bias, "bias")
    n_nodes = bias.shape[0]
    if n_nodes < n_inputs:
        raise ValueError(
            f"bias has one entry per node, inputs included: {n_inputs} inputs need at "
            f"least {n_inputs} entries, got {n_nodes}"
        )
    if activation.shape[0] != n_nodes:
        raise ValueError(
            f"activation needs one code per node ({n_nodes}), got {activation.shape[0]}"
        )
    if conn_ptr.shape[0] != order.shape[0] + 1:
        raise ValueError(
            f"conn_ptr needs one more offset than order has nodes ({order.shape[0] + 1}), "
            f"got {conn_ptr.shape[0]}"
        )
    if weights.shape[0] != sources.shape[0]:
        raise ValueError(
            f"weights needs one entry per connection ({sources.shape[0]}), got {weights.shape[0]}"
        )
    problem, at = _layout_problem(n_inputs, order, conn_ptr, sources, activation, outputs)
    if problem:
        raise ValueError(
            _layout_message(problem, at, n_inputs, n_nodes, order, conn_ptr, sources, outputs)
        )
    return n_inputs, order, conn_ptr, sources, weights, bias, activation, outputs


def _index_array(value: object, name: str) -> np.ndarray:
    """``value`` as a 1-D C-contiguous int64 array (no copy when it is one); integers only."""
    array = np.asarray(value)
    if array.dtype == np.int64 and array.ndim == 1 and array.flags.c_contiguous:
        return array
    if array.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of node indices, got shape {array.shape}")
    if array.size == 0:
        return np.zeros(0, dtype=np.int64)
    if array.dtype.kind not in "iu":
        raise ValueError(
            f"{name} must be an integer array of node indices, got dtype {array.dtype}"
        )
    if array.dtype.kind == "u" and array.max() > np.iinfo(np.int64).max:
        raise ValueError(f"{name} holds an index beyond int64: {array.max()}")
    return np.ascontiguousarray(array, dtype=np.int64)


def _real_array(value: object, name: str) -> np.ndarray:
    """``value`` as a 1-D C-contiguous float64 array (no copy when it is one)."""
    array = np.asarray(value)
    if array.dtype == np.float64 and array.ndim == 1 and array.flags.c_contiguous:
        return array
    if array.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of real numbers, got shape {array.shape}")
    if array.size and array.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be an array of real numbers, got dtype {array.dtype}")
    return np.ascontiguousarray(array, dtype=np.float64)


# What _layout_problem found (0: nothing).
_BAD_ACTIVATION, _BAD_CONN_PTR, _BAD_SOURCE, _BAD_OUTPUT, _BAD_ORDER, _TWICE, _CYCLE = range(1, 8)


@numba.njit(cache=True)
def _layout_problem(
    n_inputs: int,
    order: np.ndarray,
    conn_ptr: np.ndarray,
    sources: np.ndarray,
    activation: np.ndarray,
    outputs: np.ndarray,
) -> tuple[int, int]:
    """The first thing wrong with a network's index arrays and where, or (0, -1).

    One compiled pass (a Network is built per candidate per generation): activation
    codes, CSR offsets, every index in range, distinct evaluated nodes in a topological
    order (each node reads inputs, nodes never evaluated, or nodes before it).
    """
    n_nodes = activation.shape[0]
    for j in range(n_nodes):
        if activation[j] < IDENTITY or activation[j] > RELU:
            return _BAD_ACTIVATION, j
    n_eval = order.shape[0]
    if conn_ptr[0] != 0 or conn_ptr[n_eval] != sources.shape[0]:
        return _BAD_CONN_PTR, 0
    for k in range(n_eval):
        if conn_ptr[k + 1] < conn_ptr[k]:
            return _BAD_CONN_PTR, k + 1
    for j in range(sources.shape[0]):
        if sources[j] < 0 or sources[j] >= n_nodes:
            return _BAD_SOURCE, j
    for j in range(outputs.shape[0]):
        if outputs[j] < 0 or outputs[j] >= n_nodes:
            return _BAD_OUTPUT, j
    position = np.full(n_nodes, -1, dtype=np.int64)
    for k in range(n_eval):
        node = order[k]
        if node < n_inputs or node >= n_nodes:
            return _BAD_ORDER, k
        if position[node] >= 0:
            return _TWICE, k
        position[node] = k
    for k in range(n_eval):
        for j in range(conn_ptr[k], conn_ptr[k + 1]):
            if position[sources[j]] >= k:
                return _CYCLE, j
    return 0, -1


def _layout_message(
    problem: int,
    at: int,
    n_inputs: int,
    n_nodes: int,
    order: np.ndarray,
    conn_ptr: np.ndarray,
    sources: np.ndarray,
    outputs: np.ndarray,
) -> str:
    nodes = f"node indices in 0 .. {n_nodes - 1}"
    if problem == _BAD_ACTIVATION:
        return f"activation codes must be one of {ACTIVATIONS}; node {at} has another"
    if problem == _BAD_CONN_PTR:
        return (
            f"conn_ptr must be non-decreasing offsets from 0 to the {sources.shape[0]} "
            f"connections, got {conn_ptr.tolist()}"
        )
    if problem == _BAD_SOURCE:
        return f"sources must hold {nodes}; connection {at} has {int(sources[at])}"
    if problem == _BAD_OUTPUT:
        return f"outputs must hold {nodes}; output {at} is {int(outputs[at])}"
    if problem == _BAD_ORDER:
        return (
            f"order must hold non-input node indices in {n_inputs} .. {n_nodes - 1}; "
            f"position {at} has {int(order[at])}"
        )
    if problem == _TWICE:
        return f"order lists node {int(order[at])} twice; every evaluated node appears once"
    reader = int(np.searchsorted(conn_ptr, at, side="right")) - 1
    return (
        f"order is not a topological order: node {int(order[reader])} reads node "
        f"{int(sources[at])}, which is evaluated at or after it (a cycle?); only "
        "feed-forward networks are allowed"
    )
