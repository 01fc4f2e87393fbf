"""One generation of the on-line loop in one compiled call: the allocator's choice and the episode.

:func:`evalloc.runtime.episodes.run_episodes` is the readable reference: in Python,
``select`` picks, the domain's kernel runs one episode, ``observe`` records it. Its cost
per episode beyond the episode itself (a few microseconds of calls and checks) is a
floor of several seconds per 10^6 episodes. :class:`GenerationRunner` runs the same
generation inside numba for any allocator with a compiled rule
(:mod:`evalloc.allocators.compiled_rule`: the allocator's per-generation record and its
choose/observe pair) on the two built-in domains with
:class:`~evalloc.networks.Network` policies, and falls back to the reference for
anything else. :func:`evalloc.runtime.run_online` uses it by default for its sequential
loop. It names no allocator: numba compiles one loop per record type (cached on disk).

What stays the same, bit for bit (tests/runtime/test_compiled.py):

- the choices, returns and the allocator's state afterwards: the compiled rule runs on
  the allocator's own arrays (its record), and its index is the kernel the Python
  ``select`` calls (tests/allocators/test_compiled_rules.py checks the pairs against
  ``select``/``observe`` over random states);
- the random stream: numba draws from the same ``numpy.random.Generator`` (its bit
  generator's state is shared), with the same calls in the same order as the Python
  allocators, so the generator's state afterwards is the same;
- common random numbers: the j-th episode of the generation runs from ``starts[j]``;
- the episodes: the domains' own compiled episode functions. Mountain car's action per
  cell of the one-hot encoding is computed once per candidate and generation instead of
  once per episode, the same deterministic function of the cell.

Two things return to Python inside a generation, on the same state: the shared
deviation before any candidate has two episodes (numpy's ``np.std`` of the first
returns, once per generation: the compiled loop does not imitate numpy's summation),
and, for returns outside the range a compiled rule covers (beyond 1e50), the rest of
the generation (``select``/``observe``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba.typed import List

from evalloc.allocators import compiled_rule
from evalloc.allocators.base import EvaluationAllocator
from evalloc.domains import job_scheduling, mountain_car
from evalloc.domains.job_scheduling import ServerJobScheduling
from evalloc.domains.mountain_car import MountainCar
from evalloc.networks import Network, PackedNetworks, network_arrays, pack_networks
from evalloc.runtime.episodes import run_inline

DONE = 0  # a compiled call's outcome: every episode asked for is spent
#: The domains with a compiled generation loop.
COMPILED_DOMAINS = (MountainCar, ServerJobScheduling)


class GenerationRunner:
    """One generation of :func:`evalloc.runtime.run_online`'s sequential loop, compiled
    where it can be.

    Calls with a :class:`MountainCar` or :class:`ServerJobScheduling` domain,
    :class:`Network` policies and a started allocator with a compiled rule
    (:meth:`~evalloc.allocators.base.EvaluationAllocator.compiled_record` is not None)
    run in compiled code; any other call runs the reference,
    :func:`evalloc.runtime.episodes.run_inline`. Consecutive calls may split one
    generation's starts into chunks: the allocator's state carries over.

    Args:
        domain: the run's domain.

    Example::

        runner = GenerationRunner(domain)
        allocator.start(len(policies), len(starts))
        returns, choices = runner(policies, allocator, starts, rng)  # run_online's way
    """

    def __init__(self, domain: Any) -> None:
        self.domain = domain

    def supports(
        self, policies: list[Any], allocator: EvaluationAllocator, n_episodes: int
    ) -> bool:
        """Whether a generation of these policies and this allocator runs compiled."""
        if type(self.domain) not in COMPILED_DOMAINS:
            return False
        return _record(allocator, len(policies), n_episodes) is not None and all(
            type(p) is Network for p in policies
        )

    def __call__(
        self,
        policies: list[Any],
        allocator: EvaluationAllocator,
        starts: np.ndarray,
        rng: np.random.Generator,
        where: str = "the generation",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Spend ``len(starts)`` episodes of a started allocator; see the module docstring.

        Returns:
            (e,) float64 returns and (e,) int32 choices, in order. (The built-in domains'
            returns are finite by construction, so the reference's check for
            non-finite returns has nothing to catch here.)
        """
        e = len(starts)
        if not self.supports(policies, allocator, e):
            return run_inline(self.domain, policies, allocator, starts, rng, where)
        state = allocator.compiled_record()
        nets = self._prepare(policies)
        starts = self.domain.check_starts(starts)
        returns = np.empty(e)
        choices = np.empty(e, dtype=np.int32)
        if isinstance(self.domain, ServerJobScheduling):
            masked = self.domain.masked

            def call(first: int) -> tuple[int, int]:
                return _scheduling_generation(
                    nets, starts, masked, state, rng, first, returns, choices
                )
        else:
            lanes = type(state) in compiled_rule.IGNORES_RETURNS

            def call(first: int) -> tuple[int, int]:
                return _mountain_car_generation(
                    nets, starts, lanes, state, rng, first, returns, choices
                )

        done = _run_rule(allocator, state, call)
        if done < e:  # returns beyond the compiled rule's range: the rest in Python
            rest = run_inline(self.domain, policies, allocator, starts[done:], rng, where)
            returns[done:], choices[done:] = rest
        return returns, choices

    def _prepare(self, policies: list[Any]) -> PackedNetworks:
        for policy in policies:
            self.domain.check_network(policy)
        return pack_networks(policies)


def replay_episodes(
    domain: Any,
    policies: list[Network],
    starts: np.ndarray,
    choices: np.ndarray,
    two_at_a_time: bool = False,
) -> np.ndarray:
    """The returns of episodes j of ``policies[choices[j]]`` from ``starts[j]``, as the
    compiled loop runs them (the episodes alone, no allocator): for measurements
    (benchmarks/protocol_speed.py) and checks.

    Args:
        domain: a :class:`MountainCar` or :class:`ServerJobScheduling`.
        policies: the generation's networks.
        starts: the generation's draws, ``(e, ...)``.
        choices: ``(e,)`` candidate indices.
        two_at_a_time: mountain car only: step two episodes side by side, as the loop does
            for rules that read no return (round robin).

    Returns:
        (e,) float64 returns.
    """
    if type(domain) not in COMPILED_DOMAINS:
        raise ValueError(f"replay_episodes runs the built-in domains only, got {domain!r}")
    nets = GenerationRunner(domain)._prepare(policies)
    starts = domain.check_starts(starts)
    choices = np.ascontiguousarray(choices, dtype=np.int64)
    if (
        choices.shape != (starts.shape[0],)
        or not ((choices >= 0) & (choices < len(policies))).all()
    ):
        raise ValueError(
            f"choices must hold one candidate index in 0..{len(policies) - 1} per start"
        )
    returns = np.empty(starts.shape[0])
    if isinstance(domain, ServerJobScheduling):
        _scheduling_replay(nets, starts, domain.masked, choices, returns)
    else:
        _mountain_car_replay(nets, starts, choices, bool(two_at_a_time), returns)
    return returns


def replay_allocation(
    allocator: EvaluationAllocator, returns: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    """The choices a started allocator makes when episode j returns ``returns[j]``, made in
    the compiled loop's code (the allocator alone, no episodes): for measurements
    (benchmarks/protocol_speed.py) and checks. Leaves the allocator as
    ``select``/``observe`` would.

    Returns:
        (e,) int32 choices.
    """
    returns = np.ascontiguousarray(returns, dtype=np.float64)
    n = allocator.stats.n_candidates if allocator.compiled_record() is not None else 0
    state = _record(allocator, n, returns.shape[0])
    if state is None:
        raise ValueError(
            "replay_allocation runs a started allocator with a compiled rule "
            "(compiled_record() is not None) and budget for the returns"
        )
    choices = np.empty(returns.shape[0], dtype=np.int32)

    def call(first: int) -> tuple[int, int]:
        return _allocation_only(state, rng, first, returns, choices)

    done = _run_rule(allocator, state, call)
    for j in range(done, returns.shape[0]):  # beyond the compiled rule's range
        choices[j] = i = allocator.select(rng)
        allocator.observe(i, float(returns[j]))
    return choices


def table_allocation(
    allocator: EvaluationAllocator, rewards: np.ndarray, e: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray] | None:
    """``e`` episodes of a started allocator on a reward table, in compiled code: the j-th
    pull of arm i returns ``rewards[i, j]`` (a bandit simulation,
    :func:`evalloc.bandits.simulate`). The same choices, returns, allocator state and
    random stream as ``select``/``observe`` in Python (the rule's own compiled pair),
    many times faster.

    Returns:
        ``(returns, choices)``, float64 and int32 of shape (e,), or None when the
        allocator has no compiled rule (its caller then runs the Python loop).
    """
    rewards = np.ascontiguousarray(rewards, dtype=np.float64)
    state = _record(allocator, rewards.shape[0], e)
    if state is None:
        return None
    returns = np.empty(e)
    choices = np.empty(e, dtype=np.int32)
    pulls = np.zeros(rewards.shape[0], dtype=np.int64)

    def call(first: int) -> tuple[int, int]:
        return _table_generation(rewards, pulls, state, rng, first, returns, choices)

    done = _run_rule(allocator, state, call)
    for j in range(done, e):  # beyond the compiled rule's range
        choices[j] = i = allocator.select(rng)
        returns[j] = float(rewards[i, pulls[i]])
        pulls[i] += 1
        allocator.observe(i, float(returns[j]))
    return returns, choices


def _record(allocator: EvaluationAllocator, n_candidates: int, n_episodes: int) -> Any:
    """The allocator's compiled record if a compiled loop may spend ``n_episodes`` of
    it for ``n_candidates`` policies, else None."""
    state = allocator.compiled_record()
    if state is None or type(state) not in compiled_rule.REGISTERED or n_candidates < 1:
        return None
    stats = allocator.stats
    if stats.n_candidates != n_candidates or n_episodes > stats.remaining:
        return None
    return state


def _run_rule(
    allocator: EvaluationAllocator, state: Any, call: Callable[[int], tuple[int, int]]
) -> int:
    """Run a compiled generation function from episode 0 until it is done or falls back;
    returns the episodes it spent. ``call(first)`` returns ``(episodes done, outcome)``;
    when the rule asks for the shared deviation (numpy's ``np.std`` of the first
    returns), it is computed here, on the same state, and handed in."""
    done = 0
    while True:
        done, outcome = call(done)
        if outcome != compiled_rule.ASK_SHARED_STD:
            return done
        state.stats.shared[0] = allocator.stats.shared_std()


# -- compiled ---------------------------------------------------------------------------


@numba.njit(cache=True)
def _scheduling_networks(nets):
    """The packed networks' arrays, their plans, and scratch for the largest."""
    arrays = List()
    plans = List()
    n_nodes = 0
    for k in range(nets.offsets.shape[1] - 1):
        net = network_arrays(nets, k)
        arrays.append(net)
        plans.append(job_scheduling._plan(*net))
        n_nodes = max(n_nodes, net[4].shape[0])
    return arrays, plans, job_scheduling._scratch(n_nodes, job_scheduling.N_PAIRS)


@numba.njit(cache=True, inline="always")
def _schedule(start, masked, arrays, plans, scratch, i):
    """Candidate i's episode from ``start``."""
    x, values, out, allowed, nonzero, every, by_type, waiting, cursor, counts = scratch
    net = arrays[i]
    mine = (x, values[: net[4].shape[0]], out, allowed, nonzero, every, by_type, waiting,
            cursor, counts)  # fmt: skip
    return job_scheduling._run_schedule(start, masked, net, plans[i], mine)


@numba.njit(cache=True)
def _mountain_car_networks(nets):
    """The packed networks' arrays, an empty action table per network, and scratch."""
    arrays = List()
    n_nodes = 0
    k = nets.offsets.shape[1] - 1
    for i in range(k):
        net = network_arrays(nets, i)
        arrays.append(net)
        n_nodes = max(n_nodes, net[4].shape[0])
    table, x, values, out, all_outputs = mountain_car._scratch(n_nodes, mountain_car.N_ACTIONS)
    tables = np.full((k, table.shape[0]), -1, dtype=np.int64)
    return arrays, tables, (x, values, out, all_outputs)


@numba.njit(cache=True, inline="always")
def _drive(start, arrays, tables, scratch, i):
    """Candidate i's mountain-car episode from ``start``: its return."""
    x, values, out, all_outputs = scratch
    net = arrays[i]
    mine = (tables[i], x, values[: net[4].shape[0]], out, all_outputs)
    return -float(mountain_car._run_episode(start[0], start[1], net, mine))


@numba.njit(cache=True, inline="always")
def _spend(state, i, ret, j, returns, choices):
    """Record episode j (candidate i, return ``ret``) and let the rule take it."""
    returns[j] = ret
    choices[j] = i
    compiled_rule.answer(state.stats, i, ret)
    compiled_rule.observe(state, i, ret)


@numba.njit(cache=True)
def _scheduling_generation(nets, starts, masked, state, rng, first, returns, choices):
    """Episodes ``first ..`` of a scheduling generation; returns (episodes done, outcome)."""
    arrays, plans, scratch = _scheduling_networks(nets)
    for j in range(first, starts.shape[0]):
        i = compiled_rule.choose(state, rng)
        if i < 0:
            return j, i
        ret = _schedule(starts[j], masked, arrays, plans, scratch, i)
        _spend(state, i, ret, j, returns, choices)
    return starts.shape[0], DONE


@numba.njit(cache=True)
def _mountain_car_generation(nets, starts, lanes, state, rng, first, returns, choices):
    """Episodes ``first ..`` of a mountain-car generation; returns (episodes done, outcome).

    ``lanes``: the rule reads no return (round robin), so the episodes may run two at a
    time (mountain_car._run_lanes); the statistics then take them in order."""
    arrays, tables, scratch = _mountain_car_networks(nets)
    if lanes:
        e = starts.shape[0] - first
        picks = np.empty(e, dtype=np.int64)
        for j in range(e):
            picks[j] = compiled_rule.choose(state, rng)
        lengths = np.empty(e, dtype=np.int64)
        mountain_car._run_lanes(starts[first:], picks, arrays, tables, *scratch, lengths)
        for j in range(e):
            _spend(state, picks[j], -float(lengths[j]), first + j, returns, choices)
        return starts.shape[0], DONE
    for j in range(first, starts.shape[0]):
        i = compiled_rule.choose(state, rng)
        if i < 0:
            return j, i
        ret = _drive(starts[j], arrays, tables, scratch, i)
        _spend(state, i, ret, j, returns, choices)
    return starts.shape[0], DONE


@numba.njit(cache=True)
def _allocation_only(state, rng, first, recorded, choices):
    """The allocator's part of a generation alone: episode j's return is ``recorded[j]``."""
    for j in range(first, recorded.shape[0]):
        i = compiled_rule.choose(state, rng)
        if i < 0:
            return j, i
        _spend(state, i, recorded[j], j, recorded, choices)
    return recorded.shape[0], DONE


@numba.njit(cache=True)
def _scheduling_replay(nets, starts, masked, choices, returns):
    arrays, plans, scratch = _scheduling_networks(nets)
    for j in range(starts.shape[0]):
        returns[j] = _schedule(starts[j], masked, arrays, plans, scratch, choices[j])


@numba.njit(cache=True)
def _mountain_car_replay(nets, starts, choices, two_at_a_time, returns):
    arrays, tables, scratch = _mountain_car_networks(nets)
    if two_at_a_time:
        lengths = np.empty(starts.shape[0], dtype=np.int64)
        mountain_car._run_lanes(starts, choices, arrays, tables, *scratch, lengths)
        for j in range(starts.shape[0]):
            returns[j] = -float(lengths[j])
        return
    for j in range(starts.shape[0]):
        returns[j] = _drive(starts[j], arrays, tables, scratch, choices[j])


@numba.njit(cache=True)
def _table_generation(rewards, pulls, state, rng, first, returns, choices):
    """Episodes ``first ..`` of a bandit simulation: arm i's next pull is
    ``rewards[i, pulls[i]]``; returns (episodes done, outcome)."""
    for j in range(first, returns.shape[0]):
        i = compiled_rule.choose(state, rng)
        if i < 0:
            return j, i
        ret = rewards[i, pulls[i]]
        pulls[i] += 1
        _spend(state, i, ret, j, returns, choices)
    return returns.shape[0], DONE
