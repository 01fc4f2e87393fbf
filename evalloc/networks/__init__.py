"""The common phenotype: a feed-forward network stored as flat arrays.

NEAT genomes compile to a :class:`Network`; the fixed-topology policies of CMA-ES, the
evolution strategy and PGPE map their parameter vectors onto one (:func:`linear_network`,
:func:`mlp_network`). Domain kernels take the arrays of a network and run whole episodes
in compiled code, calling :func:`forward_into` once per step.

One module an idea, every name importable from here:

- :mod:`evalloc.networks.network`: the :class:`Network` type and its constructors;
- :mod:`evalloc.networks.layout`: the flat-array layout and its check on construction;
- :mod:`evalloc.networks.graph`: a graph of node ids and weighted edges compiled to
  that layout (in Python and, for NEAT's genomes, in numba);
- :mod:`evalloc.networks.forward`: the activation codes and the forward pass,
  compiled and reference;
- :mod:`evalloc.networks.parameter_maps`: linear and MLP policies from flat parameter
  vectors;
- :mod:`evalloc.networks.packed`: a generation's networks as one record for compiled
  loops.
"""

from __future__ import annotations

from evalloc.networks.forward import (
    ACTIVATIONS,
    IDENTITY,
    RELU,
    SIGMOID,
    SIGMOID_SLOPE,
    TANH,
    activate,
    forward_into,
    forward_reference,
)
from evalloc.networks.layout import NetworkArrays
from evalloc.networks.network import Network
from evalloc.networks.packed import PackedNetworks, network_arrays, pack_networks
from evalloc.networks.parameter_maps import (
    check_layer_sizes,
    linear_n_params,
    linear_network,
    mlp_n_params,
    mlp_network,
)

__all__ = [
    "ACTIVATIONS",
    "IDENTITY",
    "RELU",
    "SIGMOID",
    "SIGMOID_SLOPE",
    "TANH",
    "Network",
    "NetworkArrays",
    "PackedNetworks",
    "activate",
    "check_layer_sizes",
    "forward_into",
    "forward_reference",
    "linear_n_params",
    "linear_network",
    "mlp_n_params",
    "mlp_network",
    "network_arrays",
    "pack_networks",
]
