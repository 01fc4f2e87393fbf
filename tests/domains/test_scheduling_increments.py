"""The scheduling kernel's incremental outputs (evalloc.domains.sparse_argmax, point 4):
the same returns as the kernel that forms every sum exactly and as the Env, bit for bit,
and a decision rule that never takes an answer the exact sums would not give."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from domain_helpers import env_episodes, neat_like_network

from evalloc.domains import get_domain
from evalloc.domains.base import masked_argmax
from evalloc.domains.job_scheduling import N_PAIRS, _run_schedule, _scratch
from evalloc.domains.sparse_argmax import (
    IDENTITY_OUTPUTS,
    LOWEST_SUM,
    SATURATED,
    SIGMOID_OUTPUTS,
    UNDECIDED,
    build_increments,
    build_plan,
    certified,
    saturated_choice,
)
from evalloc.networks import (
    IDENTITY,
    SIGMOID,
    Network,
    activate,
    linear_network,
    mlp_n_params,
    mlp_network,
)


@numba.njit(cache=True, error_model="numpy")
def _returns(order, conn_ptr, sources, weights, bias, activation, outputs, starts, masked, exact):
    """The kernel's returns; with ``exact`` its increments switched off (an infinite error
    bound), so that every step forms the exact sums: the kernel as it was before them."""
    net = (order, conn_ptr, sources, weights, bias, activation, outputs)
    plan = build_plan(N_PAIRS, *net)
    increments = build_increments(N_PAIRS, 8.0, plan, activation)
    if exact:
        increments = (increments[0], np.inf, np.inf)
    scratch = _scratch(bias.shape[0], outputs.shape[0])
    returns = np.empty(starts.shape[0])
    for e in range(starts.shape[0]):
        returns[e] = _run_schedule(starts[e], masked, net, (plan, increments), scratch)
    return returns


def _networks(rng: np.random.Generator) -> list[Network]:
    """Linear policies at every scale (identity and NEAT's sigmoid outputs), NEAT-like
    networks with hidden nodes (saturating at large weights), tanh MLPs, and integer
    weights whose sums tie exactly."""
    nets = []
    for scale in (1e-3, 0.1, 1.0, 10.0, 1e4):
        params = rng.normal(scale=scale, size=N_PAIRS * (N_PAIRS + 1))
        identity = linear_network(params, N_PAIRS, N_PAIRS)
        codes = np.where(np.arange(2 * N_PAIRS) < N_PAIRS, IDENTITY, SIGMOID)
        nets += [identity, Network(N_PAIRS, *identity.arrays()[:5], codes, identity.outputs)]
    for n_hidden in (1, 3, 6):
        for scale in (0.3, 1.0, 3.0, 8.0):
            nets.append(neat_like_network(rng, N_PAIRS, N_PAIRS, n_hidden, scale))
        params = rng.normal(size=mlp_n_params(N_PAIRS, (n_hidden,), N_PAIRS))
        nets.append(mlp_network(params, N_PAIRS, (n_hidden,), N_PAIRS))
    for activation in (SIGMOID, IDENTITY):
        edges = [(i, o, float(rng.integers(-2, 3))) for i in range(N_PAIRS) for o in range(16, 32)]
        nets.append(Network.from_edges(N_PAIRS, range(16, 32), edges, activation=activation))
    return nets


@pytest.mark.parametrize("masked", [True, False])
def test_returns_are_the_exact_kernels_on_thousands_of_episodes(masked: bool) -> None:
    rng = np.random.default_rng(19)
    starts = get_domain("scheduling").draw_starts(rng, 150)
    nets = _networks(rng)
    for net in nets:
        incremental = _returns(*net.arrays(), starts, masked, False)
        exact = _returns(*net.arrays(), starts, masked, True)
        np.testing.assert_array_equal(incremental, exact, err_msg=repr(net))
    for net in nets:  # every one of them took the increments (a finite error bound)
        assert (
            build_increments(N_PAIRS, 8.0, build_plan(N_PAIRS, *net.arrays()), net.activation)[1]
            < np.inf
        )


@pytest.mark.parametrize("masked", [True, False])
def test_returns_are_the_envs(masked: bool) -> None:
    domain = get_domain("scheduling") if masked else type(get_domain("scheduling"))(masked=False)
    rng = np.random.default_rng(20)
    starts = domain.draw_starts(rng, 6)
    env = domain.make_env()
    for net in _networks(rng)[::2]:
        np.testing.assert_array_equal(
            domain.episodes(net, starts)[0], env_episodes(domain, net, starts, env)[0]
        )


@numba.njit(cache=True, error_model="numpy")
def _sigmoids(s: np.ndarray) -> np.ndarray:
    y = np.empty_like(s)
    for i in range(s.shape[0]):
        y[i] = activate(SIGMOID, s[i])
    return y


def test_a_decision_is_the_exact_sums_answer_for_any_sums_within_the_bound() -> None:
    """certified and saturated_choice see sums off by up to err from the exact ones; what
    they decide must be the first argmax of the exact outputs (ties, near ties,
    saturation and its boundary)."""
    rng = np.random.default_rng(6)
    decided = 0
    for trial in range(40_000):
        n = 16
        centre = rng.choice([0.0, 3.0, 7.45, 7.5, 7.6, 9.0, -30.0, LOWEST_SUM + 1.0])
        exact = centre + rng.normal(scale=rng.choice([1e-12, 1e-6, 0.01, 1.0]), size=n)
        if trial % 7 == 0:
            exact[rng.integers(n)] = exact[rng.integers(n)]  # an exact tie
        err = float(rng.choice([1e-14, 1e-10, 1e-7]))
        approx = exact + rng.uniform(-err, err, size=n)
        allowed = rng.random(n) < 0.6
        if not allowed.any():
            continue
        approx[~allowed] = -np.inf
        first = int(np.argmax(approx))
        top = float(approx[first])
        for kind in (IDENTITY_OUTPUTS, SIGMOID_OUTPUTS):
            outputs = _sigmoids(exact) if kind == SIGMOID_OUTPUTS else exact
            expected = masked_argmax(outputs, allowed)
            if certified(kind, first, top, err, approx):
                assert first == expected, (kind, exact, approx, err)
                decided += 1
            if kind == SIGMOID_OUTPUTS and top - err >= SATURATED:
                choice = saturated_choice(err, approx)
                assert choice in (UNDECIDED, expected), (exact, approx, err)
    assert decided > 20_000  # far from every decision is left to the exact sums
