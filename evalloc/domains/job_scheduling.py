"""Server job scheduling (Whiteson and Stone 2006, Sec. 4.2; Whiteson and Stone 2004).

A server completes one job per step from a queue that starts with 100 jobs and receives
one new job on each of the first 100 steps; each completed job pays its type's utility
at its age (the paper's Figure 3, slopes as in docs/design.md). The scheduler sees how many
jobs of each type wait in each of four age ranges and picks a (type, age range) pair.
Three forms with one semantics: :class:`ServerJobSchedulingEnv` (reference),
:class:`ServerJobSchedulingVectorEnv` (arrays over sub-environments) and the compiled
kernel behind :class:`ServerJobScheduling` (``episode`` / ``episodes``).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numba
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from evalloc.core import checks
from evalloc.domains.base import (
    Domain,
    DomainVectorEnv,
    Policy,
    masked_argmax,
    masked_argmax_reference,
)
from evalloc.domains.sparse_argmax import (
    REFERENCE,
    SATURATED,
    SIGMOID_OUTPUTS,
    UNDECIDED,
    approximate_argmax,
    build_increments,
    build_plan,
    certified,
    planned_argmax,
    saturated_choice,
    update_hidden,
)
from evalloc.networks import Network, forward_into

N_TYPES = 4  # job types 1..4 of the paper are type indices 0..3
N_RANGES = 4  # age ranges [0, 50), [50, 100), [100, 150), [150, inf)
RANGE_WIDTH = 50
N_PAIRS = N_TYPES * N_RANGES  # features and actions: index 4 * type_index + range_index
N_INITIAL = 100  # jobs in the queue at the start
N_ARRIVALS = 100  # one new job on each of the first 100 steps
EPISODE_STEPS = N_INITIAL + N_ARRIVALS  # one job completed per step until the queue is empty
INPUT_SCALE = 25.0  # network inputs are the counts divided by 25


def utility(type_index: int, age: int) -> float:
    """Utility of completing a job of type ``type_index + 1`` at ``age`` (docs/design.md's table).

    Args:
        type_index: 0..3 for the paper's job types 1..4.
        age: steps the job has waited, >= 0.

    Returns:
        The reward for completing it (never positive).
    """
    if type_index == 0:  # indifferent until 100 steps, then increasingly unhappy
        if age <= 50:
            return 0.0
        if age <= 100:
            return 0.0
        if age <= 150:
            return 100.0 - age
        return 250.0 - 2.0 * age
    if type_index == 1:
        if age <= 50:
            return 0.0
        if age <= 100:
            return 0.0
        if age <= 150:
            return 200.0 - 2.0 * age
        return 50.0 - age
    if type_index == 2:  # wants its job soon; indifferent once it is 100 steps old
        if age <= 50:
            return -1.0 * age
        if age <= 100:
            return 50.0 - 2.0 * age
        return -150.0
    if type_index == 3:
        if age <= 50:
            return -2.0 * age
        if age <= 100:
            return -1.0 * age - 50.0
        return -150.0
    raise ValueError("type_index must be 0, 1, 2 or 3 (job types 1..4)")


def age_range(age: int) -> int:
    """Index of the age range holding ``age``: [0, 50), [50, 100), [100, 150), [150, inf)."""
    return min(age // RANGE_WIDTH, N_RANGES - 1)


_utility = numba.njit(cache=True, error_model="numpy")(utility)

# Utilities of every (type, age) an episode can reach (ages 0..199), for the VectorEnv.
UTILITY_TABLE = np.array(
    [[utility(k, a) for a in range(EPISODE_STEPS + 1)] for k in range(N_TYPES)]
)  # (4, 201), float64


def draw_starts(rng: np.random.Generator, n: int) -> np.ndarray:
    """The job types of ``n`` episodes, ``(n, 200)`` int8 in 0..3, each type equally likely.

    Row entries 0..99 are the initial queue, front first; entry 100 + t is the job that
    arrives in step t.
    """
    return rng.integers(0, N_TYPES, size=(n, EPISODE_STEPS), dtype=np.int8)


def _observation_space() -> spaces.Box:
    return spaces.Box(0, N_INITIAL, shape=(N_PAIRS,), dtype=np.int64)


class ServerJobSchedulingEnv(gymnasium.Env[np.ndarray, np.int64]):
    """Server job scheduling as in the paper: the readable reference of its semantics.

    - Observation: the 16 counts of waiting jobs per (type, age range), int64,
      type-major: index ``4 * type_index + range_index`` (type 1's four ranges first);
      ranges [0, 50), [50, 100), [100, 150), [150, inf).
    - Actions: ``Discrete(16)``, index ``4 * type_index + range_index``: complete the
      oldest job of that type in that range (ties: the earliest in the queue); if there
      is none, the oldest job in the whole queue (ties: the earliest in the queue).
      ``info["action_mask"]`` (int8, 16) marks the non-empty pairs after every reset
      and step.
    - Reward: the completed job's utility at its current age (:func:`utility`).
    - Within a step: complete the chosen job, then every waiting job ages by one, then
      (on the first 100 steps) the new job arrives at the back of the queue with age 0.
    - Start state: 100 jobs of age 0; the episode's draw (``reset(options={"start":
      types})``, 200 types in 0..3, else ``draw_starts(self.np_random, 1)[0]``) gives
      their types in queue order, then the types of the 100 arrivals.
    - Episode end: terminated when the queue is empty, after exactly 200 steps.
      Stepping after the end raises ``RuntimeError``.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's convention)

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None:
            raise ValueError("ServerJobSchedulingEnv does not render; render_mode must be None")
        self.observation_space = _observation_space()
        self.action_space = spaces.Discrete(N_PAIRS)
        self.start: np.ndarray | None = None  # this episode's draw, (200,) int8
        self._types: list[int] = []  # the queue, front first
        self._ages: list[int] = []
        self._steps = 0

    @property
    def queue(self) -> tuple[np.ndarray, np.ndarray]:
        """The waiting jobs front first: ``(type_indices, ages)``, both int64 (copies)."""
        return np.array(self._types, dtype=np.int64), np.array(self._ages, dtype=np.int64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options={"start": types}`` fixes its 200 job types."""
        super().reset(seed=seed)
        self.start = JOB_SCHEDULING.reset_start(self.np_random, options)
        self._types = [int(k) for k in self.start[:N_INITIAL]]
        self._ages = [0] * N_INITIAL
        self._steps = 0
        obs = self._observation()
        return obs, {"action_mask": (obs > 0).astype(np.int8)}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Complete the job ``action`` = 4 * type_index + range_index asks for."""
        if self.start is None:
            raise RuntimeError("call reset() before step()")
        if not self._types:
            raise RuntimeError("the episode has ended; call reset() before stepping again")
        if not self.action_space.contains(action):
            raise ValueError(
                "action must be an integer in 0..15, 4 * type_index + age_range_index, "
                f"got {action!r}"
            )
        type_index, range_index = divmod(int(action), N_RANGES)
        position = self._oldest(lambda k, a: k == type_index and age_range(a) == range_index)
        if position is None:
            position = self._oldest(lambda k, a: True)
        assert position is not None  # the queue is not empty
        reward = utility(self._types.pop(position), self._ages.pop(position))
        self._ages = [a + 1 for a in self._ages]
        if self._steps < N_ARRIVALS:
            self._types.append(int(self.start[N_INITIAL + self._steps]))
            self._ages.append(0)
        self._steps += 1
        obs = self._observation()
        terminated = not self._types
        return obs, reward, terminated, False, {"action_mask": (obs > 0).astype(np.int8)}

    def _oldest(self, matches: Any) -> int | None:
        """Queue position of the oldest job with ``matches(type, age)``, the earliest on ties."""
        best = None
        for position, (k, a) in enumerate(zip(self._types, self._ages, strict=True)):
            if matches(k, a) and (best is None or a > self._ages[best]):
                best = position
        return best

    def _observation(self) -> np.ndarray:
        counts = np.zeros(N_PAIRS, dtype=np.int64)
        for k, a in zip(self._types, self._ages, strict=True):
            counts[N_RANGES * k + age_range(a)] += 1
        return counts


# Slot j of a vectorized queue holds job j of the draw: slots 0..99 the initial jobs
# (born at step 0), slot 100 + t the job arriving in step t (age 0 at step t + 1). Slot
# order is queue order, and ages never increase along it.
_BIRTH_STEP = np.concatenate(
    [np.zeros(N_INITIAL, dtype=np.int64), np.arange(1, N_ARRIVALS + 1, dtype=np.int64)]
)


class ServerJobSchedulingVectorEnv(DomainVectorEnv):
    """Server job scheduling for ``num_envs`` servers at once, state as arrays.

    Same semantics as :class:`ServerJobSchedulingEnv`; observations ``(num_envs, 16)``,
    ``info["action_mask"]`` ``(num_envs, 16)`` int8. Autoreset modes and reset options as
    in :class:`~evalloc.domains.base.DomainVectorEnv`.
    """

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(
            JOB_SCHEDULING,
            num_envs,
            _observation_space(),
            spaces.Discrete(N_PAIRS),
            autoreset_mode,
            render_mode,
        )
        self.waiting = np.zeros((self.num_envs, EPISODE_STEPS), dtype=np.bool_)  # slot in queue
        self.steps = np.zeros(self.num_envs, dtype=np.int64)  # (num_envs,) steps this episode
        self._counts = np.zeros((self.num_envs, N_PAIRS), dtype=np.int64)

    def _ages(self, rows: np.ndarray) -> np.ndarray:
        """Age of every slot of the given sub-environments (meaningless where not waiting)."""
        return self.steps[rows, None] - _BIRTH_STEP[None, :]

    def _count(self) -> None:
        assert self.starts is not None
        rows = np.arange(self.num_envs)
        ranges = np.clip(self._ages(rows) // RANGE_WIDTH, 0, N_RANGES - 1)
        index = rows[:, None] * N_PAIRS + N_RANGES * self.starts + ranges
        counts = np.bincount(index[self.waiting], minlength=self.num_envs * N_PAIRS)
        self._counts = counts.reshape(self.num_envs, N_PAIRS)

    def _set_state(self, mask: np.ndarray) -> None:
        self.waiting[mask] = False
        self.waiting[mask, :N_INITIAL] = True
        self.steps[mask] = 0
        self._count()

    def _advance(
        self, actions: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        assert self.starts is not None
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=np.bool_)
        truncated = np.zeros(self.num_envs, dtype=np.bool_)
        rows = np.flatnonzero(mask)
        if rows.size:
            types = self.starts[rows].astype(np.int64)
            waiting = self.waiting[rows]
            ages = self._ages(rows)
            type_index, range_index = np.divmod(actions[rows], N_RANGES)
            in_pair = (
                waiting
                & (types == type_index[:, None])
                & (np.minimum(ages // RANGE_WIDTH, N_RANGES - 1) == range_index[:, None])
            )
            # The first slot in queue order is the oldest, and the earliest on ties.
            chosen = np.where(in_pair.any(axis=1), in_pair.argmax(axis=1), waiting.argmax(axis=1))
            picked = np.arange(rows.size)
            rewards[rows] = UTILITY_TABLE[types[picked, chosen], ages[picked, chosen]]
            self.waiting[rows, chosen] = False
            arriving = rows[self.steps[rows] < N_ARRIVALS]
            self.waiting[arriving, N_INITIAL + self.steps[arriving]] = True
            self.steps[rows] += 1
            terminated[rows] = ~self.waiting[rows].any(axis=1)
            self._count()
        return rewards, terminated, truncated

    def _observe(self) -> np.ndarray:
        return self._counts.copy()

    def _info(self) -> dict[str, Any]:
        return {
            "action_mask": (self._counts > 0).astype(np.int8),
            "_action_mask": np.ones(self.num_envs, dtype=np.bool_),
        }


# -- compiled kernel ----------------------------------------------------------------
#
# Queue bookkeeping. Job q of the draw (q < 100: an initial job, born at step 0; q = 100 + t:
# the arrival of step t, born at step t + 1) waits from its birth until it is completed;
# queue order is q order, and ages never increase along it. The kernel keeps the jobs of
# each type in q order, a waiting flag per job, the 16 counts (updated as jobs leave,
# arrive and change range), and per (type, range) pair a cursor into its type's jobs. The
# pair's oldest job is the first waiting job at or after the cursor that is not too old
# for the range; jobs the cursor passes have left or are too old, and stay so, so the
# cursor only moves forward: O(1) amortized per step. The oldest job overall (the
# fallback without a mask) is the first waiting job in q order, found by a cursor too.
#
# The policy: networks whose outputs the argmax can read from sparse sums take
# evalloc.domains.sparse_argmax's exact shortcut; the others the full forward pass. On
# the shortcut, the outputs' dense part z = b + W x is updated only in the columns whose
# count changed (two to four a step), hidden nodes are evaluated only when a source
# changed, and the exact sparse sums are formed only at the steps where z's error bound
# leaves the argmax undecided (sparse_argmax, point 4).

_INPUTS = np.arange(EPISODE_STEPS + 1) / INPUT_SCALE  # network input of each count


@numba.njit(cache=True, error_model="numpy")
def _plan(order, conn_ptr, sources, weights, bias, activation, outputs):
    """A network's plan for :func:`_run_schedule`: its sparse_argmax plan and increments."""
    plan = build_plan(N_PAIRS, order, conn_ptr, sources, weights, bias, activation, outputs)
    return plan, build_increments(N_PAIRS, _INPUTS[-1], plan, activation)


@numba.njit(cache=True, error_model="numpy")
def _valid_types(types):
    for i in range(types.shape[0]):
        if types[i] < 0 or types[i] >= N_TYPES:
            return False
    return True


@numba.njit(cache=True, error_model="numpy", inline="always")
def _network_action(
    counts,
    masked,
    x,
    values,
    out,
    allowed,
    order,
    conn_ptr,
    sources,
    weights,
    bias,
    activation,
    outputs,
):
    """:meth:`ServerJobScheduling.act` in compiled code, for the 16 counts: the reference.

    ``x``, ``values``, ``out`` and ``allowed`` are scratch space. Inlined, and the
    arrays come one by one rather than in tuples: this runs every step.
    """
    for i in range(N_PAIRS):
        x[i] = counts[i] / INPUT_SCALE
        allowed[i] = counts[i] > 0 or not masked
    forward_into(x, values, order, conn_ptr, sources, weights, bias, activation, outputs, out)
    action = masked_argmax(out, allowed)
    if action < 0:  # an empty queue (a final observation): any pair will do
        allowed[:] = True
        action = masked_argmax(out, allowed)
    return action


@numba.njit(cache=True, error_model="numpy")
def _scratch(n_nodes, n_outputs):
    """Buffers of :func:`_run_schedule`, allocated once per network or generation."""
    return (
        np.empty(N_PAIRS),  # x: the reference pass's inputs
        np.empty(n_nodes),  # values: node values
        np.empty(n_outputs),  # out: the reference pass's outputs; the plan's sums
        np.empty(N_PAIRS, dtype=np.bool_),  # allowed: the reference pass's mask
        np.empty(N_PAIRS, dtype=np.int64),  # nonzero: pairs with a waiting job, ascending
        np.arange(N_PAIRS, dtype=np.int64),  # every pair, for the unmasked argmax
        np.empty(EPISODE_STEPS, dtype=np.int64),  # by_type: jobs grouped by type, q order
        np.empty(EPISODE_STEPS, dtype=np.bool_),  # waiting flag per job
        np.empty(N_PAIRS, dtype=np.int64),  # cursor per pair into by_type
        np.empty(N_PAIRS, dtype=np.int64),  # counts
    )


@numba.njit(cache=True, error_model="numpy", inline="always")
def _age(q, step):
    """Age at ``step`` of job ``q`` of the draw (born at 0, or at t + 1 for arrival t)."""
    return step if q < N_INITIAL else step - (q - N_INITIAL + 1)


@numba.njit(cache=True, error_model="numpy")
def _run_schedule(start, masked, net_arrays, net_plan, scratch):
    """One episode's return: ``net`` (its arrays and :func:`_plan`) schedules the 200 job
    types of ``start``."""
    order, conn_ptr, sources, weights, bias, activation, outputs = net_arrays
    x, values, out, allowed, nonzero, every_pair, by_type, waiting, cursor, counts = scratch
    plan, increments = net_plan
    plan_kind, hidden, w_out, b_out, tail_ptr, tail_src, tail_w, seen, hidden_value = plan
    w_by_input, err_unit, err_base = increments
    candidates = nonzero if masked else every_pair  # outside the loop: no reference counting
    incremental = err_base < np.inf
    # Only inputs feed the outputs (linear policies, NEAT's first genomes): the step
    # reads the argmax off z alone, building the sparse inputs only when undecided.
    lean = incremental and hidden.shape[0] == 0 and tail_ptr[-1] == 0
    z = b_out.copy()  # b + W x over the dense rows, for the counts in `counted`
    counted = np.zeros(N_PAIRS, dtype=np.int64)
    err = err_base  # z's error bound (sparse_argmax, point 4)
    type_start = np.zeros(N_TYPES + 1, dtype=np.int64)  # type k owns by_type[ts[k]:ts[k+1]]
    for q in range(EPISODE_STEPS):
        type_start[start[q] + 1] += 1
    for k in range(N_TYPES):
        type_start[k + 1] += type_start[k]
    fill = type_start[:N_TYPES].copy()
    for q in range(EPISODE_STEPS):
        by_type[fill[start[q]]] = q
        fill[start[q]] += 1
    initial_waiting = np.zeros(N_TYPES, dtype=np.int64)  # waiting initial jobs per type
    counts[:] = 0
    for q in range(EPISODE_STEPS):
        waiting[q] = q < N_INITIAL
    for q in range(N_INITIAL):
        initial_waiting[start[q]] += 1
        counts[N_RANGES * start[q]] += 1
    for pair in range(N_PAIRS):
        cursor[pair] = type_start[pair // N_RANGES]
    oldest = 0  # no job before this one in q order is waiting
    total = 0.0
    for step in range(EPISODE_STEPS):
        if plan_kind == REFERENCE:
            action = _network_action(
                counts,
                masked,
                x,
                values,
                out,
                allowed,
                order,
                conn_ptr,
                sources,
                weights,
                bias,
                activation,
                outputs,
            )
        else:
            first = -1
            top = -np.inf
            m = 0
            if incremental:
                for i in range(N_PAIRS):
                    c = counts[i]
                    if c != counted[i]:  # z += W[:, i] dx_i, only where a count changed
                        dx = _INPUTS[c] - _INPUTS[counted[i]]
                        for o in range(N_PAIRS):
                            z[o] += w_by_input[i, o] * dx
                        counted[i] = c
                        err += err_unit
            if lean:  # only inputs feed the outputs: the argmax of z over the candidates
                for o in range(N_PAIRS):
                    a = z[o] if counts[o] > 0 or not masked else -np.inf
                    out[o] = a
                    if a > top:
                        top = a
                        first = o
            else:
                for i in range(N_PAIRS):
                    c = counts[i]
                    values[i] = _INPUTS[c]
                    nonzero[m] = i
                    m += c != 0
                if incremental:
                    update_hidden(
                        hidden,
                        seen,
                        hidden_value,
                        order,
                        conn_ptr,
                        sources,
                        weights,
                        bias,
                        activation,
                        values,
                    )
                    first, top = approximate_argmax(
                        z,
                        tail_ptr,
                        tail_src,
                        tail_w,
                        values,
                        candidates,
                        m if masked else N_PAIRS,
                        out,
                    )
            action = first
            # A branch, not a select: the next step goes on with `first` while the check runs.
            if not (incremental and certified(plan_kind, first, top, err, out)):
                action = UNDECIDED
                if incremental and plan_kind == SIGMOID_OUTPUTS and top - err >= SATURATED:
                    action = saturated_choice(err, out)
                if action == UNDECIDED:  # the exact sums
                    if lean:
                        for i in range(N_PAIRS):
                            c = counts[i]
                            values[i] = _INPUTS[c]
                            nonzero[m] = i
                            m += c != 0
                    action = planned_argmax(
                        plan_kind,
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
                        m,
                        candidates,
                        m if masked else N_PAIRS,  # m > 0: the queue is never empty here
                        out,
                    )
        k = action // N_RANGES
        r = action % N_RANGES
        if counts[action] > 0:  # the oldest job of the pair
            p = cursor[action]
            while True:
                q = by_type[p]
                if waiting[q] and (r == N_RANGES - 1 or _age(q, step) < RANGE_WIDTH * (r + 1)):
                    break
                p += 1
            cursor[action] = p
        else:  # the oldest job in the queue
            while not waiting[oldest]:
                oldest += 1
            q = oldest
            k = start[q]
            r = min(_age(q, step) // RANGE_WIDTH, N_RANGES - 1)
        age = _age(q, step)
        waiting[q] = False
        if q < N_INITIAL:
            initial_waiting[k] -= 1
        counts[N_RANGES * k + r] -= 1
        total += UTILITY_TABLE[k, age]
        # Every waiting job ages by one; those turning 50, 100 or 150 change range.
        for r in range(1, N_RANGES):
            born = step + 1 - RANGE_WIDTH * r
            if born == 0:
                for kind in range(N_TYPES):
                    counts[N_RANGES * kind + r - 1] -= initial_waiting[kind]
                    counts[N_RANGES * kind + r] += initial_waiting[kind]
            elif 1 <= born <= N_ARRIVALS and waiting[N_INITIAL + born - 1]:
                kind = start[N_INITIAL + born - 1]
                counts[N_RANGES * kind + r - 1] -= 1
                counts[N_RANGES * kind + r] += 1
        if step < N_ARRIVALS:
            waiting[N_INITIAL + step] = True
            counts[N_RANGES * start[N_INITIAL + step]] += 1
    return total


@numba.njit(cache=True, error_model="numpy")
def _episode_kernel(order, conn_ptr, sources, weights, bias, activation, outputs, start, masked):
    if not _valid_types(start):
        return np.nan, -1
    net_arrays = (order, conn_ptr, sources, weights, bias, activation, outputs)
    plan = _plan(*net_arrays)
    scratch = _scratch(bias.shape[0], outputs.shape[0])
    return _run_schedule(start, masked, net_arrays, plan, scratch), EPISODE_STEPS


@numba.njit(cache=True, error_model="numpy")
def _episodes_kernel(order, conn_ptr, sources, weights, bias, activation, outputs, starts, masked):
    net_arrays = (order, conn_ptr, sources, weights, bias, activation, outputs)
    plan = _plan(*net_arrays)
    scratch = _scratch(bias.shape[0], outputs.shape[0])
    n = starts.shape[0]
    returns = np.empty(n)
    for e in range(n):
        returns[e] = _run_schedule(starts[e], masked, net_arrays, plan, scratch)
    return returns, np.full(n, EPISODE_STEPS, dtype=np.int64)


@numba.njit(cache=True, error_model="numpy")
def _act_batch_kernel(order, conn_ptr, sources, weights, bias, activation, outputs, counts, masked):
    x = np.empty(N_PAIRS)
    values = np.empty(bias.shape[0])
    out = np.empty(outputs.shape[0])
    allowed = np.empty(N_PAIRS, dtype=np.bool_)
    actions = np.empty(counts.shape[0], dtype=np.int64)
    for e in range(counts.shape[0]):
        actions[e] = _network_action(
            counts[e],
            masked,
            x,
            values,
            out,
            allowed,
            order,
            conn_ptr,
            sources,
            weights,
            bias,
            activation,
            outputs,
        )
    return actions


class ServerJobScheduling(Domain):
    """The server job scheduling domain (see :class:`ServerJobSchedulingEnv`).

    Network encoding: 16 inputs, the observation's counts divided by 25; 16 outputs, one
    per action. The action is the first argmax over the non-empty pairs (``masked``,
    the default) or over all 16 (``masked=False``; an empty pair then falls back to the
    oldest job, as in the Env).

    Starts: ``(n, 200)`` int8 job types in 0..3 (initial queue, then arrivals).

    Args:
        masked: restrict a network's argmax to the non-empty pairs.
    """

    name = "scheduling"
    env_id = "evalloc/ServerJobScheduling-v0"
    n_inputs = N_PAIRS
    n_outputs = N_PAIRS
    start_shape = (EPISODE_STEPS,)
    start_dtype = np.int8
    start_description = "a start is 200 job types, each 0, 1, 2 or 3"

    def __init__(self, masked: bool = True) -> None:
        super().__init__()
        self.masked = checks.boolean(masked, "masked")

    def _draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return draw_starts(rng, n)

    def _valid_starts(self, starts: np.ndarray) -> np.ndarray:
        valid = (starts >= 0) & (starts < N_TYPES)  # np.isin(starts, range(4)), faster
        if not np.issubdtype(starts.dtype, np.integer):
            valid &= starts == np.trunc(starts)
        return np.asarray(valid.all(axis=1))

    def _episode(self, net: Network, start: np.ndarray) -> tuple[float, int]:
        if (
            type(start) is not np.ndarray
            or start.dtype != np.int8
            or start.shape != (EPISODE_STEPS,)
        ):
            start = self.check_starts(np.asarray(start)[None])[0]
        episode_return, length = _episode_kernel(*net.arrays(), start, self.masked)
        if length < 0:
            self.check_starts(start[None])  # raises, saying what is expected
        return episode_return, length

    def _episodes(self, net: Network, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        returns, lengths = _episodes_kernel(*net.arrays(), starts, self.masked)
        return returns, lengths

    def encode(self, obs: np.ndarray) -> np.ndarray:
        """The 16 network inputs: the counts divided by 25."""
        return np.asarray(obs, dtype=np.float64) / INPUT_SCALE

    def act(self, net: Network, obs: np.ndarray) -> int:
        """The first argmax of ``net``'s outputs, over the non-empty pairs if ``masked``.

        On an empty queue (the final observation, where no step follows) the argmax
        is over all pairs, so that the action is still a valid one.
        """
        out = net.forward(self.encode(obs))
        if self.masked and np.any(obs):  # an empty queue (a final observation): any pair
            return masked_argmax_reference(out, np.asarray(obs) > 0)
        return int(np.argmax(out))

    def _act_batch(self, net: Network, observations: np.ndarray) -> np.ndarray:
        observations = np.asarray(observations, dtype=np.int64)
        if observations.ndim != 2 or observations.shape[1] != N_PAIRS:
            raise ValueError(
                f"observations must have shape (num_envs, {N_PAIRS}), got {observations.shape}"
            )
        actions: np.ndarray = _act_batch_kernel(*net.arrays(), observations, self.masked)
        return actions


JOB_SCHEDULING = ServerJobScheduling()


# -- reference policies ---------------------------------------------------------------


def random_policy(rng: np.random.Generator) -> Policy:
    """A policy that picks uniformly among the non-empty (type, age range) pairs."""
    return lambda obs, info: int(rng.choice(np.flatnonzero(info["action_mask"])))


def oldest_job_first(env: gymnasium.Env) -> Policy:
    """First come, first served: always complete the job at the front of ``env``'s queue.

    The front job is the oldest (the earliest of the oldest), so asking for its pair
    completes exactly that job. Reads the queue of ``env.unwrapped``, a
    :class:`ServerJobSchedulingEnv`.
    """
    scheduler = env.unwrapped
    if not isinstance(scheduler, ServerJobSchedulingEnv):
        raise TypeError(f"oldest_job_first needs a ServerJobSchedulingEnv, got {scheduler}")

    def policy(obs: np.ndarray, info: dict[str, Any]) -> int:
        types, ages = scheduler.queue
        return int(N_RANGES * types[0] + age_range(int(ages[0])))

    return policy
