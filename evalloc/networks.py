"""The common phenotype: a feed-forward network stored as flat arrays.

NEAT genomes compile to a :class:`Network`; the fixed-topology policies of CMA-ES and
the evolution strategy map their parameter vectors onto one (:func:`linear_network`,
:func:`mlp_network`). Domain kernels take the arrays of a network and run whole
episodes in compiled code, calling :func:`forward_into` once per step.

Layout. Nodes are numbered ``0 .. n_nodes - 1``; the first ``n_inputs`` are the
inputs. Every other node that is evaluated appears once in ``order`` (a topological
order), and its incoming connections are ``sources[conn_ptr[k]:conn_ptr[k + 1]]``
with the matching ``weights`` for the node ``order[k]``. A node's value is
``activation(bias[node] + sum(weights * values[sources]))``. ``outputs`` lists the
output nodes in action order. A node that is never evaluated (an output without
incoming connections, say) keeps the value of its activation at its bias.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from evalloc.core import checks

# Activation codes, one per node (np.int64 array ``activation``).
IDENTITY = 0
SIGMOID = 1  # NEAT's steepened sigmoid 1 / (1 + exp(-4.9 x)) (Stanley and Miikkulainen 2002)
TANH = 2
RELU = 3
ACTIVATIONS = {"identity": IDENTITY, "sigmoid": SIGMOID, "tanh": TANH, "relu": RELU}

SIGMOID_SLOPE = 4.9

NetworkArrays = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]
"""``(order, conn_ptr, sources, weights, bias, activation, outputs)``, as kernels take them."""


@dataclass(frozen=True, eq=False)
class Network:
    """A feed-forward network as flat arrays (see the module docstring for the layout).

    Build one with :meth:`from_edges`, :func:`linear_network` or :func:`mlp_network`
    rather than by hand. Any construction checks the layout (integer index arrays, every
    index in range, ``conn_ptr`` a valid CSR offset array, ``order`` a topological order
    of distinct non-input nodes) and stores C-contiguous int64/float64 copies, so the
    compiled kernels never read outside the arrays; do not modify them afterwards.

    Raises:
        ValueError: saying which array is wrong and what is allowed.
    """

    n_inputs: int
    order: np.ndarray  # (n_eval,), int64: evaluated nodes, topologically sorted
    conn_ptr: np.ndarray  # (n_eval + 1,), int64: CSR offsets into sources/weights
    sources: np.ndarray  # (n_conn,), int64: source node of each incoming connection
    weights: np.ndarray  # (n_conn,), float64
    bias: np.ndarray  # (n_nodes,), float64
    activation: np.ndarray  # (n_nodes,), int64: activation code per node
    outputs: np.ndarray  # (n_outputs,), int64: output nodes in action order

    def __post_init__(self) -> None:
        n_inputs = checks.integer(self.n_inputs, "n_inputs", low=0)
        order = _index_array(self.order, "order")
        conn_ptr = _index_array(self.conn_ptr, "conn_ptr")
        sources = _index_array(self.sources, "sources")
        activation = _index_array(self.activation, "activation")
        outputs = _index_array(self.outputs, "outputs")
        weights = _real_array(self.weights, "weights")
        bias = _real_array(self.bias, "bias")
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
                f"weights needs one entry per connection ({sources.shape[0]}), "
                f"got {weights.shape[0]}"
            )
        problem, at = _layout_problem(n_inputs, order, conn_ptr, sources, activation, outputs)
        if problem:
            raise ValueError(
                _layout_message(problem, at, n_inputs, n_nodes, order, conn_ptr, sources, outputs)
            )
        for name, value in (
            ("n_inputs", n_inputs),
            ("order", order),
            ("conn_ptr", conn_ptr),
            ("sources", sources),
            ("weights", weights),
            ("bias", bias),
            ("activation", activation),
            ("outputs", outputs),
        ):
            object.__setattr__(self, name, value)

    @property
    def n_nodes(self) -> int:
        return int(self.bias.shape[0])

    @property
    def n_outputs(self) -> int:
        return int(self.outputs.shape[0])

    @property
    def n_connections(self) -> int:
        return int(self.sources.shape[0])

    def arrays(self) -> NetworkArrays:
        """The arrays compiled kernels take, in the order :func:`forward_into` takes them."""
        return (
            self.order,
            self.conn_ptr,
            self.sources,
            self.weights,
            self.bias,
            self.activation,
            self.outputs,
        )

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Outputs for one input vector, through the compiled forward pass."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.shape != (self.n_inputs,):
            raise ValueError(
                f"network expects an input vector of shape ({self.n_inputs},), got {x.shape}"
            )
        values = np.empty(self.n_nodes)
        out = np.empty(self.n_outputs)
        forward_into(x, values, *self.arrays(), out)
        return out

    def check_io(self, n_inputs: int, n_outputs: int, what: str) -> None:
        """Raise ``ValueError`` unless the network has the given input and output sizes."""
        if self.n_inputs != n_inputs or self.n_outputs != n_outputs:
            raise ValueError(
                f"{what} needs a network with {n_inputs} inputs and {n_outputs} outputs; "
                f"this one has {self.n_inputs} inputs and {self.n_outputs} outputs"
            )

    @classmethod
    def from_edges(
        cls,
        n_inputs: int,
        output_ids: Sequence[int],
        edges: Iterable[tuple[int, int, float]],
        bias: dict[int, float] | None = None,
        activation: dict[int, int] | int = SIGMOID,
    ) -> Network:
        """Compile a graph given by node ids and weighted edges.

        Args:
            n_inputs: input nodes are the ids ``0 .. n_inputs - 1``.
            output_ids: ids of the output nodes, in action order.
            edges: ``(source_id, target_id, weight)`` for every enabled connection.
                Ids other than inputs and outputs are hidden nodes. Edges into an
                input, or edges that form a cycle, are rejected.
            bias: bias per non-input node id (default 0).
            activation: one activation code for every non-input node, or one per id.

        Returns:
            The network, with nodes renumbered: inputs first, then outputs, then
            hidden nodes in ascending id order.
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
                act_arr[k] = (
                    activation if isinstance(activation, (int, np.integer)) else activation[i]
                )
        return cls(
            n_inputs=n_inputs,
            order=np.asarray(order, dtype=np.int64),
            conn_ptr=conn_ptr,
            sources=np.asarray(sources, dtype=np.int64),
            weights=np.asarray(weights, dtype=np.float64),
            bias=bias_arr,
            activation=act_arr,
            outputs=np.arange(n_inputs, n_inputs + len(output_ids), dtype=np.int64),
        )

    @classmethod
    def from_edge_arrays(
        cls,
        n_inputs: int,
        n_outputs: int,
        sources: np.ndarray,
        targets: np.ndarray,
        weights: np.ndarray,
        node_ids: np.ndarray,
        node_bias: np.ndarray,
        activation: int = SIGMOID,
    ) -> Network:
        """:meth:`from_edges` for a graph held in arrays, in compiled code: the same network.

        The NEAT genome's compilation, once per genome; for a 16-16 genome about 30 times
        faster than :meth:`from_edges` and identical to it, array for array
        (tests/test_networks.py).

        Args:
            n_inputs: input nodes are the ids ``0 .. n_inputs - 1``; the outputs are the
                next ``n_outputs`` ids, in order.
            sources, targets, weights: ``(n_edges,)`` int64, int64, float64, one entry per
                connection, in the order :meth:`from_edges` would take them.
            node_ids, node_bias: ``(m,)`` non-input node ids (ascending) and their biases;
                nodes not listed get bias 0 (as ``from_edges``'s ``bias`` dict).
            activation: one activation code for every non-input node.

        Raises:
            ValueError: as :meth:`from_edges` does, for edges into inputs, negative ids or
                a cycle.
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
        return cls(n_inputs, *arrays)


class PackedNetworks(NamedTuple):
    """A population of networks as one record: each array field of :class:`Network`
    concatenated over the networks, for compiled loops over a whole generation.
    :func:`network_arrays` gives network k's arrays back as views."""

    n_inputs: int  # inputs of every network
    order: np.ndarray  # (sum n_eval,) int64
    conn_ptr: np.ndarray  # (sum (n_eval + 1),) int64
    sources: np.ndarray  # (sum n_conn,) int64
    weights: np.ndarray  # (sum n_conn,) float64
    bias: np.ndarray  # (sum n_nodes,) float64
    activation: np.ndarray  # (sum n_nodes,) int64
    outputs: np.ndarray  # (sum n_outputs,) int64
    offsets: np.ndarray  # (7, K + 1) int64: network k's part of field f (in the order
    # above, order first) is offsets[f, k] : offsets[f, k + 1]


def pack_networks(networks: Sequence[Network]) -> PackedNetworks:
    """The networks (all with the same number of inputs) as one :class:`PackedNetworks`."""
    if not networks or len({n.n_inputs for n in networks}) != 1:
        raise ValueError("pack_networks needs at least one network, all with the same inputs")
    fields = list(zip(*(n.arrays() for n in networks), strict=True))
    offsets = np.zeros((len(fields), len(networks) + 1), dtype=np.int64)
    for f, arrays in enumerate(fields):
        np.cumsum([a.shape[0] for a in arrays], out=offsets[f, 1:])
    order, conn_ptr, sources, weights, bias, activation, outputs = (
        np.concatenate(arrays) for arrays in fields
    )
    return PackedNetworks(
        networks[0].n_inputs, order, conn_ptr, sources, weights, bias, activation, outputs, offsets
    )


@numba.njit(cache=True, inline="always")
def network_arrays(packed: PackedNetworks, k: int) -> Any:
    """Network k's :data:`NetworkArrays`, views into ``packed``."""
    o = packed.offsets
    return (
        packed.order[o[0, k] : o[0, k + 1]],
        packed.conn_ptr[o[1, k] : o[1, k + 1]],
        packed.sources[o[2, k] : o[2, k + 1]],
        packed.weights[o[3, k] : o[3, k + 1]],
        packed.bias[o[4, k] : o[4, k + 1]],
        packed.activation[o[5, k] : o[5, k + 1]],
        packed.outputs[o[6, k] : o[6, k + 1]],
    )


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
    """:meth:`Network.from_edge_arrays` in compiled code: :meth:`Network.from_edges`'s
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


# error_model="numpy": division by zero gives inf instead of raising. The sigmoid's
# divisor is never zero, and without the check numba would keep a raise path in the
# forward pass that costs several times the pass itself (measured: 170 vs 36 ns for a
# 20-3 network).
@numba.njit(cache=True, inline="always", error_model="numpy")
def _activate(code: int, s: float) -> float:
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
            values[i] = _activate(activation[i], bias[i])
    for k in range(order.shape[0]):
        node = order[k]
        s = bias[node]
        for j in range(conn_ptr[k], conn_ptr[k + 1]):
            # An unsigned index spares numba's negative-index wraparound on this gather,
            # the pass's most frequent operation (sources are valid node numbers).
            s += weights[j] * values[numba.uint64(sources[j])]
        values[node] = _activate(activation[node], s)
    for o in range(outputs.shape[0]):
        out[o] = values[outputs[o]]


def forward_reference(net: Network, x: np.ndarray) -> np.ndarray:
    """Plain numpy forward pass, the readable reference for :func:`forward_into`."""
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
