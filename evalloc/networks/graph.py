"""Graph compilation: a network given as node ids and weighted edges, laid out as flat
arrays (:mod:`evalloc.networks.layout`).

Two ways, the same arrays: :func:`layout_from_edges` in Python, for graphs built by hand
(:meth:`Network.from_edges <evalloc.networks.network.Network.from_edges>`), and
:func:`layout_from_edge_arrays`, the same numbering, Kahn order and CSR layout in compiled
code, for the NEAT genomes of every generation
(:meth:`Network.from_edge_arrays <evalloc.networks.network.Network.from_edge_arrays>`;
tests/test_networks.py holds the two to the same arrays).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numba
import numpy as np

from evalloc.networks.forward import IDENTITY
from evalloc.networks.layout import NetworkArrays


def layout_from_edges(
    n_inputs: int,
    output_ids: Sequence[int],
    edges: Iterable[tuple[int, int, float]],
    bias: dict[int, float] | None,
    activation: dict[int, int] | int,
) -> NetworkArrays:
    """The arrays of :meth:`Network.from_edges
    <evalloc.networks.network.Network.from_edges>` (which documents the arguments).

    Raises:
        ValueError: for repeated or input output ids, negative ids, edges into an input,
            or a cycle.
    """
    bias = bias or {}
    edges = list(edges)
    output_set = set(output_ids)
    if len(output_set) != len(output_ids) or any(o < n_inputs for o in output_set):
        raise ValueError(
            f"output ids must be distinct and not input ids (0..{n_inputs - 1}), "
            f"got {list(output_ids)}"
        )
    ids = set(range(n_inputs)) | output_set
    for s, t, _ in edges:
        if s < 0 or t < 0:
            raise ValueError(f"edge {s}->{t}: node ids must be non-negative")
        ids.add(s)
        ids.add(t)
        if t < n_inputs:
            raise ValueError(f"edge {s}->{t} enters input node {t}; inputs take no edges")
    hidden = sorted(i for i in ids if i >= n_inputs and i not in output_set)
    index = {i: i for i in range(n_inputs)}
    for k, i in enumerate(list(output_ids) + hidden):
        index[i] = n_inputs + k
    n_nodes = len(index)

    incoming: list[list[tuple[int, float]]] = [[] for _ in range(n_nodes)]
    for s, t, w in edges:
        incoming[index[t]].append((index[s], float(w)))
    order = _topological_order(n_inputs, n_nodes, incoming)

    conn_ptr = np.zeros(len(order) + 1, dtype=np.int64)
    sources: list[int] = []
    weights: list[float] = []
    for k, node in enumerate(order):
        for s, w in incoming[node]:
            sources.append(s)
            weights.append(w)
        conn_ptr[k + 1] = len(sources)
    bias_arr = np.zeros(n_nodes)
    act_arr = np.full(n_nodes, IDENTITY, dtype=np.int64)
    for i, k in index.items():
        if i >= n_inputs:
            bias_arr[k] = bias.get(i, 0.0)
            act_arr[k] = activation if isinstance(activation, (int, np.integer)) else activation[i]
    return (
        np.asarray(order, dtype=np.int64),
        conn_ptr,
        np.asarray(sources, dtype=np.int64),
        np.asarray(weights, dtype=np.float64),
        bias_arr,
        act_arr,
        np.arange(n_inputs, n_inputs + len(output_ids), dtype=np.int64),
    )


def layout_from_edge_arrays(
    n_inputs: int,
    n_outputs: int,
    sources: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    node_ids: np.ndarray,
    node_bias: np.ndarray,
    activation: int,
) -> NetworkArrays:
    """:func:`layout_from_edges` for a graph held in arrays, in compiled code: the arrays
    of :meth:`Network.from_edge_arrays <evalloc.networks.network.Network.from_edge_arrays>`
    (which documents the arguments).

    Raises:
        ValueError: as :func:`layout_from_edges` does, for edges into inputs, negative ids
            or a cycle.
    """
    sources = np.ascontiguousarray(sources, dtype=np.int64)
    targets = np.ascontiguousarray(targets, dtype=np.int64)
    if sources.size and (sources.min() < 0 or targets.min() < 0):
        bad = int(np.flatnonzero((sources < 0) | (targets < 0))[0])
        raise ValueError(f"edge {sources[bad]}->{targets[bad]}: node ids must be non-negative")
    if targets.size and targets.min() < n_inputs:
        bad = int(np.flatnonzero(targets < n_inputs)[0])
        raise ValueError(
            f"edge {sources[bad]}->{targets[bad]} enters input node {targets[bad]}; "
            "inputs take no edges"
        )
    arrays = _compile_graph(
        n_inputs,
        n_outputs,
        sources,
        targets,
        np.ascontiguousarray(weights, dtype=np.float64),
        np.ascontiguousarray(node_ids, dtype=np.int64),
        np.ascontiguousarray(node_bias, dtype=np.float64),
        activation,
    )
    if arrays[0].shape[0] < arrays[4].shape[0] - n_inputs:
        raise ValueError("the connections form a cycle; only feed-forward networks are allowed")
    return arrays


def _topological_order(
    n_inputs: int, n_nodes: int, incoming: list[list[tuple[int, float]]]
) -> list[int]:
    """Non-input nodes in an order where every node follows its sources (Kahn)."""
    pending = [len({s for s, _ in incoming[n] if s >= n_inputs}) for n in range(n_nodes)]
    users: list[list[int]] = [[] for _ in range(n_nodes)]
    for n in range(n_inputs, n_nodes):
        for s in {s for s, _ in incoming[n]}:
            if s >= n_inputs:
                users[s].append(n)
    ready = [n for n in range(n_inputs, n_nodes) if pending[n] == 0]
    order: list[int] = []
    while ready:
        n = ready.pop(0)
        order.append(n)
        for u in users[n]:
            pending[u] -= 1
            if pending[u] == 0:
                ready.append(u)
    if len(order) != n_nodes - n_inputs:
        raise ValueError("the connections form a cycle; only feed-forward networks are allowed")
    return order


@numba.njit(cache=True)
def _compile_graph(n_inputs, n_outputs, sources, targets, weights, node_ids, node_bias, act):
    """:func:`layout_from_edge_arrays` in compiled code: :func:`layout_from_edges`'s
    numbering, Kahn order and CSR layout, step for step. A cycle shows as ``order``
    shorter than the non-input nodes."""
    n_edges = sources.shape[0]
    first_hidden = n_inputs + n_outputs
    # Hidden ids: those the edges name beyond the inputs and outputs, ascending.
    ids = np.concatenate((sources, targets))
    hidden = np.unique(ids[ids >= first_hidden])
    n_nodes = first_hidden + hidden.shape[0]

    def index(i):
        return i if i < first_hidden else first_hidden + np.searchsorted(hidden, i)

    src = np.empty(n_edges, dtype=np.int64)
    dst = np.empty(n_edges, dtype=np.int64)
    for e in range(n_edges):
        src[e] = index(sources[e])
        dst[e] = index(targets[e])
    # Incoming connections per node in edge order (a stable counting sort by target).
    in_ptr = np.zeros(n_nodes + 1, dtype=np.int64)
    for e in range(n_edges):
        in_ptr[dst[e] + 1] += 1
    for n in range(n_nodes):
        in_ptr[n + 1] += in_ptr[n]
    fill = in_ptr[:-1].copy()
    by_target = np.empty(n_edges, dtype=np.int64)
    for e in range(n_edges):
        by_target[fill[dst[e]]] = e
        fill[dst[e]] += 1
    # Kahn's algorithm as _topological_order: pending = distinct non-input sources,
    # users of each node in ascending order, a FIFO of ready nodes.
    seen = np.full(n_nodes, -1, dtype=np.int64)
    pending = np.zeros(n_nodes, dtype=np.int64)
    user_ptr = np.zeros(n_nodes + 1, dtype=np.int64)
    for n in range(n_inputs, n_nodes):
        for k in range(in_ptr[n], in_ptr[n + 1]):
            s = src[by_target[k]]
            if s >= n_inputs and seen[s] != n:
                seen[s] = n
                pending[n] += 1
                user_ptr[s + 1] += 1
    for n in range(n_nodes):
        user_ptr[n + 1] += user_ptr[n]
    users = np.empty(user_ptr[n_nodes], dtype=np.int64)
    fill = user_ptr[:-1].copy()
    seen[:] = -1
    for n in range(n_inputs, n_nodes):
        for k in range(in_ptr[n], in_ptr[n + 1]):
            s = src[by_target[k]]
            if s >= n_inputs and seen[s] != n:
                seen[s] = n
                users[fill[s]] = n
                fill[s] += 1
    queue = np.empty(n_nodes - n_inputs, dtype=np.int64)
    head, tail = 0, 0
    for n in range(n_inputs, n_nodes):
        if pending[n] == 0:
            queue[tail] = n
            tail += 1
    while head < tail:
        n = queue[head]
        head += 1
        for k in range(user_ptr[n], user_ptr[n + 1]):
            u = users[k]
            pending[u] -= 1
            if pending[u] == 0:
                queue[tail] = u
                tail += 1
    order = queue[:tail].copy()
    conn_ptr = np.zeros(tail + 1, dtype=np.int64)
    conn_sources = np.empty(n_edges, dtype=np.int64)
    conn_weights = np.empty(n_edges)
    c = 0
    for k in range(tail):
        n = order[k]
        for j in range(in_ptr[n], in_ptr[n + 1]):
            conn_sources[c] = src[by_target[j]]
            conn_weights[c] = weights[by_target[j]]
            c += 1
        conn_ptr[k + 1] = c
    bias = np.zeros(n_nodes)  # from the listed nodes that are in the graph; later ones win
    for m in range(node_ids.shape[0]):
        i = node_ids[m]
        if n_inputs <= i < first_hidden:
            bias[i] = node_bias[m]
        elif i >= first_hidden:
            r = np.searchsorted(hidden, i)
            if r < hidden.shape[0] and hidden[r] == i:
                bias[first_hidden + r] = node_bias[m]
    activation = np.full(n_nodes, IDENTITY, dtype=np.int64)
    activation[n_inputs:] = act
    outputs = np.arange(n_inputs, first_hidden, dtype=np.int64)
    return order, conn_ptr, conn_sources[:c], conn_weights[:c], bias, activation, outputs
