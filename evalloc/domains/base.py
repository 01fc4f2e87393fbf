"""What every domain offers: the :class:`Domain` contract and the shared vectorized Env.

A domain comes in three forms with one semantics (docs/design.md, "Domains"): a gymnasium
``Env`` (the readable reference), a natively vectorized ``VectorEnv`` (state as arrays
over sub-environments), and a compiled episode kernel that runs whole episodes of a
:class:`~evalloc.networks.Network` policy without returning to Python per step. The
randomness of an episode (a *start*: mountain car's start state, scheduling's 200 job
types) is drawn in numpy by :meth:`Domain.draw_starts` from an explicit
``numpy.random.Generator`` and handed to whichever form runs it, so all three give
identical returns and episode lengths for identical draws and policies.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import gymnasium
import numba
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from evalloc.core import checks
from evalloc.networks import Network

Policy = Callable[[np.ndarray, dict[str, Any]], int]
"""A policy for the reference Env path: ``action = policy(observation, info)``."""


class Domain(ABC):
    """One of the paper's domains: its draws, its compiled kernel and its environments.

    Attributes:
        name: registry key in :data:`evalloc.domains.DOMAINS`.
        env_id: gymnasium id of the Env (``gymnasium.make``) and VectorEnv
            (``gymnasium.make_vec``).
        n_inputs: network inputs the domain's encoding produces.
        n_outputs: network outputs the domain reads, one per action.
        start_shape: shape of one row of :meth:`draw_starts` (one episode's draw).
        start_dtype: dtype of the draws.
        start_description: what a valid draw is, in words, for error messages.

    Example:
        >>> import numpy as np
        >>> from evalloc.domains import get_domain
        >>> from evalloc.networks import linear_network, linear_n_params
        >>> domain = get_domain("mountain-car")
        >>> rng = np.random.default_rng(0)
        >>> net = linear_network(rng.normal(size=linear_n_params(20, 3)), 20, 3)
        >>> episode_return, length = domain.episode(net, domain.draw_starts(rng, 1)[0])
    """

    name: str
    env_id: str
    n_inputs: int
    n_outputs: int
    start_shape: tuple[int, ...]
    start_dtype: type[np.generic]
    start_description: str

    def __init__(self) -> None:
        # The last network that passed check_network: the on-line loop calls episode()
        # a million times per run, mostly with a network it has used before, so the
        # check is paid once per network rather than once per episode.
        self._checked: Network | None = None

    # -- randomness ---------------------------------------------------------------

    def draw_starts(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw the randomness of ``n`` episodes.

        Args:
            rng: the only source of randomness.
            n: number of episodes, at least 1.

        Returns:
            One start per row (the shape and dtype are the domain's; see its docstring).
        """
        checks.generator(rng)
        n = checks.integer(n, "n", low=1, why="the number of episodes")
        return self._draw(rng, n)

    @abstractmethod
    def _draw(self, rng: np.random.Generator, n: int) -> np.ndarray: ...

    def check_starts(self, starts: Any) -> np.ndarray:
        """Validate rows of draws given by a user; returns them as an array of ``start_dtype``.

        Args:
            starts: ``(n, *start_shape)`` values, as :meth:`draw_starts` returns them.

        Raises:
            ValueError: saying what a valid start is, if a shape or value is wrong.
        """
        array = np.asarray(starts)
        if (
            array.ndim != 1 + len(self.start_shape)
            or array.shape[1:] != self.start_shape
            or array.shape[0] < 1
            or not (np.issubdtype(array.dtype, np.number) or array.dtype == np.bool_)
        ):
            raise ValueError(
                f"{self.name} starts must be an array of shape (n, "
                f"{', '.join(map(str, self.start_shape))}), rows of draw_starts; got "
                f"{'shape ' + str(array.shape) if array.ndim else repr(starts)}"
            )
        valid = self._valid_starts(array)
        if not valid.all():
            bad = int(np.flatnonzero(~valid)[0])
            raise ValueError(
                f"invalid {self.name} start {array[bad]!r} (row {bad}): {self.start_description}"
            )
        return np.ascontiguousarray(array, dtype=self.start_dtype)

    def reset_start(self, rng: np.random.Generator, options: dict[str, Any] | None) -> np.ndarray:
        """The draw an Env's ``reset`` uses: ``options["start"]``, checked, else one from ``rng``.

        Raises:
            ValueError: for another option, or a start that is not a valid draw.
        """
        options = dict(options or {})
        start = options.pop("start", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; allowed: 'start'")
        if start is None:
            return self.draw_starts(rng, 1)[0]
        return self.check_starts(np.asarray(start)[None])[0]

    @abstractmethod
    def _valid_starts(self, starts: np.ndarray) -> np.ndarray:
        """Whether each row of ``starts`` (shape already checked) is a valid draw, ``(n,)`` bool."""

    # -- compiled episodes ----------------------------------------------------------

    def check_network(self, net: Network) -> None:
        """Raise ``ValueError`` unless ``net`` is a :class:`Network` with this domain's
        input and output sizes (a Network's layout is checked when it is built, so the
        kernels never index outside its arrays)."""
        if net is self._checked and net is not None:
            return
        if not isinstance(net, Network):
            raise ValueError(
                f"the {self.name} domain runs an evalloc.networks.Network (e.g. from "
                f"linear_network or a searcher's policy()), got {net!r}"
            )
        net.check_io(self.n_inputs, self.n_outputs, f"the {self.name} domain")
        self._checked = net

    def episode(self, net: Network, start: np.ndarray) -> tuple[float, int]:
        """Run one episode of ``net`` from ``start`` in compiled code.

        Args:
            net: the policy; must have ``n_inputs`` inputs and ``n_outputs`` outputs.
            start: one row of :meth:`draw_starts`.

        Returns:
            ``(episode_return, episode_length)``.
        """
        self.check_network(net)
        return self._episode(net, start)

    def episodes(self, net: Network, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run one episode of ``net`` per row of ``starts`` in compiled code.

        Args:
            net: the policy; must have ``n_inputs`` inputs and ``n_outputs`` outputs.
            starts: rows of :meth:`draw_starts`, shape ``(n, *start_shape)``.

        Returns:
            ``(returns, lengths)``: ``(n,)`` float64 and ``(n,)`` int64.
        """
        self.check_network(net)
        return self._episodes(net, self.check_starts(starts))

    @abstractmethod
    def _episode(self, net: Network, start: np.ndarray) -> tuple[float, int]: ...

    @abstractmethod
    def _episodes(self, net: Network, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    # -- reference path -------------------------------------------------------------

    @abstractmethod
    def encode(self, obs: np.ndarray) -> np.ndarray:
        """Network inputs, ``(n_inputs,)`` float64, for one Env observation (numpy reference)."""

    @abstractmethod
    def act(self, net: Network, obs: np.ndarray) -> int:
        """The action ``net`` takes on one Env observation: what the kernel does each step."""

    def act_batch(self, net: Network, observations: np.ndarray) -> np.ndarray:
        """The actions ``net`` takes on a batch of VectorEnv observations, ``(num_envs,)`` int64.

        The same decisions as :meth:`act` row by row, computed in compiled code.
        """
        self.check_network(net)
        return self._act_batch(net, observations)

    @abstractmethod
    def _act_batch(self, net: Network, observations: np.ndarray) -> np.ndarray: ...

    def network_policy(self, net: Network) -> Policy:
        """``net`` as a :data:`Policy` for the Env path (see :func:`run_episode`)."""
        self.check_network(net)
        return lambda obs, info: self.act(net, obs)

    def make_env(self, **kwargs: Any) -> gymnasium.Env:
        """``gymnasium.make(self.env_id, **kwargs)``."""
        return gymnasium.make(self.env_id, **kwargs)

    def make_vec(self, num_envs: int, **kwargs: Any) -> VectorEnv:
        """The natively vectorized environment through ``gymnasium.make_vec``."""
        return gymnasium.make_vec(
            self.env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
        )


def run_episode(
    env: gymnasium.Env,
    policy: Policy,
    *,
    start: np.ndarray | None = None,
    seed: int | None = None,
) -> tuple[float, int]:
    """Run one episode of ``policy`` in a gymnasium Env, one Python step at a time.

    Args:
        env: an environment of one of the domains (wrapped or not).
        policy: ``action = policy(observation, info)``.
        start: the episode's draw (``options={"start": start}``); drawn by the Env if None.
        seed: passed to ``env.reset``.

    Returns:
        ``(episode_return, episode_length)``, rewards summed in step order.
    """
    options = None if start is None else {"start": start}
    obs, info = env.reset(seed=seed, options=options)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total += float(reward)
        steps += 1
        if terminated or truncated:
            return total, steps


@numba.njit(cache=True, error_model="numpy")
def masked_argmax(values: np.ndarray, mask: np.ndarray) -> int:
    """Index of the largest of ``values`` where ``mask`` is set, as ``np.argmax`` picks it.

    The first maximum wins ties, and a NaN counts as the maximum (``np.argmax``'s rule);
    -1 when the mask is empty. Compiled, for the kernels.
    """
    best = -1
    for i in range(values.shape[0]):
        if mask[i] and (best < 0 or argmax_prefers(values[i], values[best])):
            best = i
    return best


@numba.njit(cache=True, inline="always")
def argmax_prefers(value: float, best: float) -> bool:
    """``np.argmax``'s rule for a value met after the best so far: it wins if larger,
    or if a NaN where the best is not (a tie keeps the earlier). Compiled, inlined into
    every argmax of the kernels (:func:`masked_argmax`, :mod:`evalloc.domains.sparse_argmax`)."""
    return value > best or (np.isnan(value) and not np.isnan(best))


def masked_argmax_reference(values: np.ndarray, mask: np.ndarray) -> int:
    """Numpy reference of :func:`masked_argmax`."""
    allowed = np.flatnonzero(mask)
    if allowed.size == 0:
        return -1
    return int(allowed[np.argmax(values[allowed])])


class DomainVectorEnv(VectorEnv, ABC):
    """Autoreset bookkeeping shared by the domains' natively vectorized environments.

    Subclasses keep their state as arrays over sub-environments and implement
    :meth:`_set_state`, :meth:`_advance`, :meth:`_observe` (and :meth:`_info`); this class
    handles gymnasium 1.x's autoreset modes (``metadata["autoreset_mode"]``):

    - ``NEXT_STEP`` (default): a sub-environment that ended in one step is reset by the
      next ``step``, which returns its start observation with reward 0 and ignores its
      action.
    - ``SAME_STEP``: it is reset within the step that ended it; ``info["final_obs"]``
      and ``info["final_info"]`` hold what the ended episode returned.
    - ``DISABLED``: stepping an ended sub-environment raises; reset it with
      ``reset(options={"reset_mask": mask})``.

    Reset options: ``"starts"``, an array ``(num_envs, ...)`` of draws
    (:meth:`Domain.draw_starts` rows) for the sub-environments being reset (rows of the
    others are ignored); without it, draws come from ``self.np_random``. Autoresets
    always draw from ``self.np_random``. ``self.starts`` holds every sub-environment's
    current draw.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        domain: Domain,
        num_envs: int,
        single_observation_space: gymnasium.Space,
        single_action_space: gymnasium.spaces.Discrete,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
    ) -> None:
        num_envs = checks.integer(num_envs, "num_envs", low=1)
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                f"got {autoreset_mode!r}"
            ) from None
        if render_mode is not None:
            raise ValueError(f"{type(self).__name__} does not render; render_mode must be None")
        self.domain = domain
        self.num_envs = int(num_envs)
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.single_observation_space = single_observation_space
        self.single_action_space = single_action_space
        self._n_actions = int(single_action_space.n)
        self.observation_space = batch_space(single_observation_space, self.num_envs)
        self.action_space = batch_space(single_action_space, self.num_envs)
        self.starts: np.ndarray | None = None
        self._ended = np.zeros(self.num_envs, dtype=np.bool_)  # ended in the last step

    # -- hooks for subclasses -------------------------------------------------------

    @abstractmethod
    def _set_state(self, mask: np.ndarray) -> None:
        """Put the sub-environments in ``mask`` at the start ``self.starts[mask]``."""

    @abstractmethod
    def _advance(
        self, actions: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step the sub-environments in ``mask``; rewards, terminated, truncated ``(num_envs,)``.

        Entries outside ``mask`` are 0 / False.
        """

    @abstractmethod
    def _observe(self) -> np.ndarray:
        """The current observations, ``(num_envs, ...)``."""

    def _info(self) -> dict[str, Any]:
        """The current per-sub-environment info, in gymnasium's vector layout."""
        return {}

    # -- gymnasium API --------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-environments, or those in ``options["reset_mask"]``.

        Args:
            seed: reseeds ``self.np_random``.
            options: ``"reset_mask"`` (bool ``(num_envs,)``) and ``"starts"``
                (``(num_envs, ...)`` draws; the rows of reset sub-environments are used).

        Returns:
            ``(observations, info)``.
        """
        super().reset(seed=seed)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        starts = options.pop("starts", None)
        if options:
            raise ValueError(
                f"unknown reset options {sorted(options)}; allowed: 'reset_mask', 'starts'"
            )
        if mask is None:
            mask = np.ones(self.num_envs, dtype=np.bool_)
        elif (
            not isinstance(mask, np.ndarray)
            or mask.dtype != np.bool_
            or mask.shape != (self.num_envs,)
            or not mask.any()
        ):
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({self.num_envs},) "
                f"with at least one True, got {mask!r}"
            )
        elif self.starts is None:
            raise RuntimeError("reset all sub-environments (no reset_mask) before a masked reset")
        if starts is None:
            rows = self.domain.draw_starts(self.np_random, int(mask.sum()))
        else:
            starts = self.domain.check_starts(starts)
            if starts.shape[0] != self.num_envs:
                raise ValueError(
                    f"options['starts'] must have one row per sub-environment "
                    f"({self.num_envs}), got {starts.shape[0]}"
                )
            rows = starts[mask]
        self._start_where(mask, rows)
        self._ended[mask] = False
        return self._observe(), self._info()

    def _start_where(self, mask: np.ndarray, rows: np.ndarray) -> None:
        if self.starts is None:
            self.starts = np.empty((self.num_envs, *rows.shape[1:]), dtype=rows.dtype)
        self.starts[mask] = rows
        self._set_state(mask)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-environment (see the class docstring for autoresets).

        Args:
            actions: ``(num_envs,)`` integer actions of the single action space.

        Returns:
            ``(observations, rewards, terminations, truncations, info)``.
        """
        if self.starts is None:
            raise RuntimeError("call reset() before step()")
        actions = self._check_actions(actions)
        everyone = np.ones(self.num_envs, dtype=np.bool_)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            resetting = self._ended.copy()
            if resetting.any():
                rows = self.domain.draw_starts(self.np_random, int(resetting.sum()))
                self._start_where(resetting, rows)
            rewards, terminated, truncated = self._advance(actions, ~resetting)
            self._ended = terminated | truncated
            return self._observe(), rewards, terminated, truncated, self._info()
        if self.autoreset_mode == AutoresetMode.DISABLED:
            if self._ended.any():
                raise RuntimeError(
                    f"sub-environments {np.flatnonzero(self._ended).tolist()} have ended; "
                    "with autoreset disabled, reset them with "
                    "reset(options={'reset_mask': mask}) before stepping"
                )
            rewards, terminated, truncated = self._advance(actions, everyone)
            self._ended = terminated | truncated
            return self._observe(), rewards, terminated, truncated, self._info()
        # SAME_STEP
        rewards, terminated, truncated = self._advance(actions, everyone)
        ended = terminated | truncated
        info = self._info()
        if ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i, obs in zip(np.flatnonzero(ended), self._observe()[ended], strict=True):
                final_obs[i] = obs
            final_info = dict(info)
            rows = self.domain.draw_starts(self.np_random, int(ended.sum()))
            self._start_where(ended, rows)
            info = {
                **self._info(),
                "final_obs": final_obs,
                "_final_obs": ended,
                "final_info": final_info,
                "_final_info": ended,
            }
        return self._observe(), rewards, terminated, truncated, info

    def _check_actions(self, actions: Any) -> np.ndarray:
        array = np.asarray(actions)
        n = self._n_actions
        if (
            array.shape != (self.num_envs,)
            or not np.issubdtype(array.dtype, np.integer)
            or (array < 0).any()
            or (array >= n).any()
        ):
            raise ValueError(
                f"actions must be an integer array of shape ({self.num_envs},) with values "
                f"in 0..{n - 1}, got {actions!r}"
            )
        return array.astype(np.int64)
