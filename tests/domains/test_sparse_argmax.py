"""evalloc.domains.sparse_argmax, the domain kernels' argmax shortcut: the same action as the full
forward pass, bit for bit."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from domain_helpers import neat_like_network, random_network

from evalloc.domains.base import masked_argmax
from evalloc.domains.sparse_argmax import (
    IDENTITY_OUTPUTS,
    MAYBE_SATURATED,
    REFERENCE,
    SATURATED,
    SIGMOID_OUTPUTS,
    build_plan,
    planned_argmax,
    sigmoid_argmax,
)
from evalloc.networks import (
    IDENTITY,
    SIGMOID,
    TANH,
    Network,
    activate,
    forward_into,
    linear_network,
    mlp_n_params,
    mlp_network,
)


@numba.njit(cache=True, error_model="numpy")
def sigmoid(s: np.ndarray) -> np.ndarray:
    """The kernels' sigmoid, element by element (numpy's vectorized exp can differ in the
    last bit from the libm exp that compiled code and the forward pass use)."""
    y = np.empty_like(s)
    for i in range(s.shape[0]):
        y[i] = activate(SIGMOID, s[i])
    return y


def reference_action(net: Network, x: np.ndarray, allowed: np.ndarray) -> int:
    values, out = np.empty(net.n_nodes), np.empty(net.n_outputs)
    forward_into(x, values, *net.arrays(), out)
    return int(masked_argmax(out, allowed))


@numba.njit(cache=True, error_model="numpy")
def _planned(plan, order, conn_ptr, sources, weights, bias, activation, outputs, x, allowed):
    values = np.empty(bias.shape[0])
    values[: x.shape[0]] = x
    nonzero = np.flatnonzero(x != 0.0)
    cand = np.flatnonzero(allowed)
    kind, hidden, w_out, b_out, tail_ptr, tail_src, tail_w, seen, hidden_value = plan
    return planned_argmax(
        kind,
        hidden,
        w_out,
        b_out,
        tail_ptr,
        tail_src,
        tail_w,
        seen,
        hidden_value,
        order,
        conn_ptr,
        sources,
        weights,
        bias,
        activation,
        values,
        nonzero,
        nonzero.shape[0],
        cand,
        cand.shape[0],
        np.empty(outputs.shape[0]),
    )


def planned_action(net: Network, x: np.ndarray, allowed: np.ndarray) -> int:
    plan = build_plan(net.n_inputs, *net.arrays())
    assert plan[0] != REFERENCE
    return int(_planned(plan, *net.arrays(), x, allowed))


def test_sigmoid_argmax_agrees_with_the_full_sigmoid_on_saturation_ties_and_near_ties() -> None:
    rng = np.random.default_rng(0)
    edges = [MAYBE_SATURATED, 7.4973, 7.49730, 7.497307, SATURATED, 7.5, 0.0, -0.0, -140.0]
    special = [np.inf, -np.inf, np.nan, -150.0, -1e300, 1e300, 30.0, 5.0, -3.0]
    for trial in range(20_000):
        n = int(rng.integers(1, 17))
        kind = trial % 4
        if kind == 0:  # near-ties around a random centre
            centre = rng.uniform(-20, 12)
            sums = centre + rng.integers(-3, 4, n) * rng.choice([1e-16, 1e-13, 1e-9, 1e-4])
        elif kind == 1:  # around the saturation boundary
            sums = rng.choice(edges, n) + rng.normal(scale=rng.choice([0.0, 1e-12, 0.05]), size=n)
        elif kind == 2:  # spread out, with specials
            sums = rng.normal(scale=rng.choice([0.5, 5.0, 50.0]), size=n)
            sums[rng.random(n) < 0.1] = rng.choice(special)
        else:  # exact ties
            sums = rng.choice(rng.normal(scale=4.0, size=3), n)
        allowed = rng.random(n) < 0.7
        cand = np.flatnonzero(allowed)
        expected = masked_argmax(sigmoid(sums), allowed)
        assert sigmoid_argmax(sums, cand, cand.shape[0]) == expected, (sums, allowed)


def test_sigmoid_argmax_takes_the_first_saturated_output_even_with_a_smaller_sum() -> None:
    sums = np.array([7.5, 9.0, 20.0, 7.49])
    everyone = np.arange(4)
    assert sigmoid(sums)[0] == 1.0 and sigmoid(sums)[3] < 1.0  # the trap: argmax(s) is 2
    assert sigmoid_argmax(sums, everyone, 4) == 0
    assert sigmoid_argmax(sums, np.array([1, 2, 3]), 3) == 1
    assert sigmoid_argmax(sums, np.array([3]), 1) == 3
    assert sigmoid_argmax(sums, np.array([], dtype=np.int64), 0) == -1


def test_the_plan_kind_follows_the_output_layer() -> None:
    rng = np.random.default_rng(1)
    assert build_plan(16, *neat_like_network(rng, 16, 16, 3).arrays())[0] == SIGMOID_OUTPUTS
    linear = linear_network(rng.normal(size=272), 16, 16)
    assert build_plan(16, *linear.arrays())[0] == IDENTITY_OUTPUTS
    mlp = mlp_network(rng.normal(size=mlp_n_params(16, (5,), 16)), 16, (5,), 16)
    assert build_plan(16, *mlp.arrays())[0] == IDENTITY_OUTPUTS
    edges = [(0, 2, 1.0), (1, 3, 1.0)]
    assert build_plan(2, *Network.from_edges(2, [2, 3], edges, activation=TANH).arrays())[0] == 0
    feeding = Network.from_edges(2, [2, 3], [*edges, (2, 3, 1.0)], activation=SIGMOID)
    assert build_plan(2, *feeding.arrays())[0] == REFERENCE  # an output feeds another
    infinite = Network.from_edges(2, [2, 3], [(0, 2, math.inf), (1, 3, 1.0)])
    assert build_plan(2, *infinite.arrays())[0] == REFERENCE  # inf * 0 would be NaN
    net = Network.from_edges(2, [2, 3], [(0, 2, 1.0)], activation=SIGMOID)
    unreached = Network(2, net.order[:1], net.conn_ptr[:2], *net.arrays()[2:])
    assert build_plan(2, *unreached.arrays())[0] == REFERENCE  # output 3 is never evaluated


@pytest.mark.parametrize("n_hidden", [0, 2, 6])
@pytest.mark.parametrize("scale", [0.3, 1.0, 8.0, 1e3])
def test_planned_argmax_takes_the_reference_action_on_sparse_inputs(
    n_hidden: int, scale: float
) -> None:
    rng = np.random.default_rng(int(10 * n_hidden + scale))
    for _ in range(30):
        networks = [neat_like_network(rng, 16, 16, n_hidden, scale)]
        if n_hidden == 0:
            networks.append(linear_network(rng.normal(scale=scale, size=272), 16, 16))
        else:
            params = rng.normal(scale=scale, size=mlp_n_params(16, (n_hidden,), 16))
            networks.append(mlp_network(params, 16, (n_hidden,), 16))
        for net in networks:
            for _ in range(20):
                x = rng.integers(0, 5, 16) / 25.0 * (rng.random(16) < 0.35)
                if rng.random() < 0.2:
                    x[rng.integers(16)] = -0.0  # a signed zero among the inputs
                allowed = rng.random(16) < rng.choice([0.3, 1.0])
                if not allowed.any():
                    continue
                assert planned_action(net, x, allowed) == reference_action(net, x, allowed)


@numba.njit(cache=True, error_model="numpy")
def _planned_sequence(plan, order, conn_ptr, sources, weights, bias, activation, outputs, xs):
    """The actions for the input rows ``xs``, one plan throughout (its memo reused)."""
    values = np.empty(bias.shape[0])
    sums = np.empty(outputs.shape[0])
    cand = np.arange(outputs.shape[0])
    actions = np.empty(xs.shape[0], dtype=np.int64)
    kind, hidden, w_out, b_out, tail_ptr, tail_src, tail_w, seen, hidden_value = plan
    for r in range(xs.shape[0]):
        values[: xs.shape[1]] = xs[r]
        nonzero = np.flatnonzero(xs[r] != 0.0)
        actions[r] = planned_argmax(
            kind,
            hidden,
            w_out,
            b_out,
            tail_ptr,
            tail_src,
            tail_w,
            seen,
            hidden_value,
            order,
            conn_ptr,
            sources,
            weights,
            bias,
            activation,
            values,
            nonzero,
            nonzero.shape[0],
            cand,
            cand.shape[0],
            sums,
        )
    return actions


def test_the_hidden_nodes_memo_gives_the_reference_over_a_sequence_of_inputs() -> None:
    """Inputs change a few at a time, as the scheduling counts do, and sometimes return to
    earlier values: hidden nodes reuse their values exactly when their sources repeat."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        net = neat_like_network(rng, 16, 16, int(rng.integers(1, 7)), 2.0)
        xs = np.zeros((300, 16))
        x = rng.integers(0, 5, 16) / 25.0
        for r in range(300):
            for i in rng.choice(16, size=int(rng.integers(0, 4)), replace=False):
                x[i] = rng.integers(0, 4) / 25.0
            xs[r] = x
        plan = build_plan(16, *net.arrays())
        actions = _planned_sequence(plan, *net.arrays(), xs)
        everyone = np.ones(16, dtype=np.bool_)
        expected = [reference_action(net, row, everyone) for row in xs]
        np.testing.assert_array_equal(actions, expected)


def test_planned_argmax_matches_on_exact_ties_from_quantized_weights() -> None:
    rng = np.random.default_rng(2)
    for activation in (SIGMOID, IDENTITY):
        for _ in range(50):
            edges = [(i, o, float(rng.integers(-2, 3))) for i in range(16) for o in range(16, 32)]
            bias = {
                o: float(rng.integers(-1, 2)) * rng.choice([0.0, -0.0, 1.0]) for o in range(16, 32)
            }
            net = Network.from_edges(16, range(16, 32), edges, bias=bias, activation=activation)
            for _ in range(10):
                x = rng.integers(0, 3, 16) / 25.0
                allowed = rng.random(16) < 0.6
                if allowed.any():
                    assert planned_action(net, x, allowed) == reference_action(net, x, allowed)


def test_reference_plans_are_left_to_the_full_pass() -> None:
    """Random graphs (outputs feeding nodes, mixed activations) get the REFERENCE plan, which
    the kernels answer with forward_into; the Env agreement tests cover that path."""
    rng = np.random.default_rng(3)
    kinds = {int(build_plan(16, *random_network(rng, 16, 16, 3).arrays())[0]) for _ in range(20)}
    assert kinds == {REFERENCE}
