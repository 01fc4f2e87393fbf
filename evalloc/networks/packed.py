"""A population of networks as one record, for compiled loops over a whole generation.

The fast path (:mod:`evalloc.runtime.compiled`) hands a generation's networks to one
numba call; a record of concatenated arrays is one argument whatever the population's
size, and :func:`network_arrays` gives network k's arrays back as views, no copy.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numba
import numpy as np

from evalloc.networks.network import Network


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
