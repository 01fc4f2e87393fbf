"""The network type: a feed-forward network stored as flat arrays.

:class:`Network` holds the arrays of :mod:`evalloc.networks.layout`, checked on
construction; its constructors from a graph are :mod:`evalloc.networks.graph`'s, and
:func:`~evalloc.networks.forward.forward_into` is the pass that runs it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from evalloc.networks import graph
from evalloc.networks.forward import SIGMOID, forward_into
from evalloc.networks.layout import NetworkArrays, checked_arrays


@dataclass(frozen=True, eq=False)
class Network:
    """A feed-forward network as flat arrays (:mod:`evalloc.networks.layout` gives the layout).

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
        checked = checked_arrays(self.n_inputs, *self.arrays())
        for name, value in zip(_FIELDS, checked, strict=True):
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
        return cls(
            n_inputs, *graph.layout_from_edges(n_inputs, output_ids, edges, bias, activation)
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
        arrays = graph.layout_from_edge_arrays(
            n_inputs, n_outputs, sources, targets, weights, node_ids, node_bias, activation
        )
        return cls(n_inputs, *arrays)


# The fields in declaration order, which is the order checked_arrays returns them in.
_FIELDS = tuple(field.name for field in fields(Network))
