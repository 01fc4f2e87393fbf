"""Mountain car: the paper's physics, start distribution, step cap and network encoding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from evalloc.domains import get_domain, run_episode
from evalloc.domains.mountain_car import (
    MAX_STEPS,
    N_REGIONS,
    P_MAX,
    P_MIN,
    V_MAX,
    V_MIN,
    MountainCarEnv,
    _physics_step,
    _region,
    physics_step,
    region,
    velocity_network,
    velocity_policy,
)
from evalloc.networks import IDENTITY, Network

DOMAIN = get_domain("mountain-car")


def constant_network(action: int) -> Network:
    """A network whose output ``action`` is always the largest."""
    outputs = [20, 21, 22]
    return Network.from_edges(20, outputs, [], bias={outputs[action]: 1.0}, activation=IDENTITY)


def test_physics_follows_the_paper_equations_inside_the_bounds() -> None:
    p, v = -0.3, 0.01
    for throttle in (-1.0, 0.0, 1.0):
        expected_v = v + 0.001 * throttle - 0.0025 * math.cos(3 * p)
        assert physics_step(p, v, throttle) == (p + expected_v, expected_v)


def test_velocity_is_bounded() -> None:
    # At p = 0 gravity pulls left (cos 0 = 1): from v = -0.07 pushing left exceeds the bound.
    assert physics_step(0.0, V_MIN, -1.0)[1] == V_MIN
    # At p = -pi / 3, cos(3p) = -1: gravity pushes right, and so does the throttle.
    p = -math.pi / 3
    assert math.cos(3 * p) == pytest.approx(-1.0)
    assert physics_step(p, V_MAX, 1.0)[1] == V_MAX


def test_position_is_bounded_and_the_left_wall_stops_the_car() -> None:
    position, velocity = physics_step(-1.19, -0.07, -1.0)
    assert position == P_MIN and velocity == 0.0
    # At the wall, gravity (cos(-3.6) < 0) pushes right: the car leaves it, keeping v.
    position, velocity = physics_step(P_MIN, 0.0, 1.0)
    assert velocity == 0.0 + 0.001 * 1.0 - 0.0025 * math.cos(3.0 * P_MIN) > 0.0
    assert position == P_MIN + velocity
    assert physics_step(0.49, 0.07, 1.0)[0] == P_MAX


def test_compiled_physics_and_regions_are_bit_identical_to_the_python_ones() -> None:
    rng = np.random.default_rng(0)
    for p, v in DOMAIN.draw_starts(rng, 20000):
        for throttle in (-1.0, 0.0, 1.0):
            assert _physics_step(p, v, throttle) == physics_step(p, v, throttle)
        assert _region(p, P_MIN, P_MAX) == region(p, P_MIN, P_MAX)
        assert _region(v, V_MIN, V_MAX) == region(v, V_MIN, V_MAX)


def test_reaching_the_goal_terminates_the_episode() -> None:
    env = MountainCarEnv()
    obs, _ = env.reset(options={"start": (0.45, 0.07)})
    obs, reward, terminated, truncated, _ = env.step(2)
    assert (obs[0], reward, terminated, truncated) == (P_MAX, -1.0, True, False)
    assert DOMAIN.episode(constant_network(2), np.array([0.45, 0.07])) == (-1.0, 1)


def test_episodes_are_cut_after_2500_steps() -> None:
    # Coasting from rest at the valley floor (cos(3p) = 0) never reaches the goal.
    start = np.array([-math.pi / 6, 0.0])
    net = constant_network(1)
    env = MountainCarEnv()
    env.reset(options={"start": start})
    for step in range(1, MAX_STEPS + 1):
        _, reward, terminated, truncated, _ = env.step(1)
        assert reward == -1.0
        assert not terminated
        assert truncated == (step == MAX_STEPS)
    with pytest.raises(RuntimeError, match="ended"):
        env.step(1)
    assert DOMAIN.episode(net, start) == (-float(MAX_STEPS), MAX_STEPS)
    assert run_episode(env, DOMAIN.network_policy(net), start=start) == (-2500.0, 2500)


def test_starts_cover_the_whole_state_space_uniformly() -> None:
    starts = DOMAIN.draw_starts(np.random.default_rng(2024), 100_000)
    p, v = starts[:, 0], starts[:, 1]
    assert (p >= P_MIN).all() and (p < P_MAX).all()
    assert (v >= V_MIN).all() and (v <= V_MAX).all()
    assert p.min() < P_MIN + 1e-3 and p.max() > P_MAX - 1e-3
    assert v.min() < V_MIN + 1e-4 and v.max() > V_MAX - 1e-4
    assert stats.kstest(p, stats.uniform(P_MIN, P_MAX - P_MIN).cdf).pvalue > 0.01
    assert stats.kstest(v, stats.uniform(V_MIN, V_MAX - V_MIN).cdf).pvalue > 0.01
    assert abs(stats.pearsonr(p, v).statistic) < 0.01  # independent coordinates


def test_draws_are_consecutive_pairs_of_the_generator() -> None:
    together = DOMAIN.draw_starts(np.random.default_rng(4), 3)
    rng = np.random.default_rng(4)
    one_by_one = np.concatenate([DOMAIN.draw_starts(rng, 1) for _ in range(3)])
    np.testing.assert_array_equal(together, one_by_one)


@pytest.mark.parametrize(("low", "high"), [(P_MIN, P_MAX), (V_MIN, V_MAX)])
def test_regions_split_at_the_edges_with_the_top_edge_in_the_last(low: float, high: float) -> None:
    assert region(low, low, high) == 0
    assert region(high, low, high) == N_REGIONS - 1
    assert region(np.nextafter(high, -np.inf), low, high) == N_REGIONS - 1
    width = (high - low) / N_REGIONS
    eps = 1e-9 * (high - low)
    for k in range(1, N_REGIONS):
        edge = low + k * width
        assert region(edge - eps, low, high) == k - 1
        assert region(edge + eps, low, high) == k
        for x in (np.nextafter(edge, -np.inf), edge, np.nextafter(edge, np.inf)):
            assert _region(x, low, high) == region(x, low, high)
            assert region(x, low, high) in (k - 1, k)


def test_zero_velocity_is_in_the_upper_half() -> None:
    assert region(0.0, V_MIN, V_MAX) == N_REGIONS // 2
    assert region(-1e-12, V_MIN, V_MAX) == N_REGIONS // 2 - 1


def test_encoding_is_one_hot_per_variable() -> None:
    for p, v in [(P_MIN, V_MIN), (P_MAX, V_MAX), (-0.5, 0.0), (0.1, -0.03)]:
        x = DOMAIN.encode(np.array([p, v]))
        assert x.shape == (20,) and x.sum() == 2.0
        assert x[region(p, P_MIN, P_MAX)] == 1.0
        assert x[N_REGIONS + region(v, V_MIN, V_MAX)] == 1.0


def test_velocity_network_is_the_velocity_policy() -> None:
    net = velocity_network()
    rng = np.random.default_rng(1)
    for obs in DOMAIN.draw_starts(rng, 2000):
        assert DOMAIN.act(net, obs) == velocity_policy(obs, {})
    starts = DOMAIN.draw_starts(rng, 50)
    env = DOMAIN.make_env()
    hand = [run_episode(env, velocity_policy, start=start) for start in starts]
    assert list(zip(*DOMAIN.episodes(net, starts), strict=True)) == hand
