"""One run of an experiment, fully described by a frozen, hashable configuration.

A :class:`RunConfig` names the domain, the searcher and the allocator with their
parameters, the population, the length of the run and its seed. Nothing else decides
the numbers a run produces, so the configuration's canonical JSON is its identity: the
same configuration always maps to the same results folder (:attr:`RunConfig.folder_name`),
which is what lets an interrupted grid resume without redoing finished runs.

The searcher's generator and the on-line loop's seed are two independent streams
spawned from the run's seed (:meth:`RunConfig.seeds`), so runs that differ only in the
allocator share the initial population and the episodes' random starts (common random
numbers, as in the loop's docstring).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import reprlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evalloc import paper
from evalloc.core import checks

HASH_LENGTH = 10  # hex digits of sha256 in a folder name: 40 bits, collisions negligible

Params = tuple[tuple[str, Any], ...]  # sorted (name, value) pairs: hashable and frozen


def _scalar(value: Any, name: str, what: str) -> Any:
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        value = value.item()
    if value is not None and not isinstance(value, (bool, int, float, str)):
        raise ValueError(
            f"{what} parameter {name}={reprlib.repr(value)} must be a number, a string, a "
            "bool, None or "
            "a list of those (runs are described by JSON values)"
        )
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{what} parameter {name}={value!r} must be finite")
    return value


def freeze_params(params: Mapping[str, Any] | Params | None, what: str) -> Params:
    """Sorted ``(name, value)`` pairs of JSON scalars (or tuples of them), validated.

    Args:
        params: a mapping (or already frozen pairs) of parameter names to values; a
            value is a finite number, a string, a bool, None, or a list of those (kept
            as a tuple, e.g. hidden layer sizes).
        what: what the parameters belong to, for error messages.

    Returns:
        The parameters as a tuple of pairs sorted by name.

    Raises:
        ValueError: for a name that is not a string or a value of another kind.
    """
    items: dict[str, Any] = {}
    for name, value in dict(params or {}).items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"{what} parameter names must be non-empty strings, got {name!r}")
        if isinstance(value, (list, tuple)):
            items[name] = tuple(_scalar(v, name, what) for v in value)
        else:
            items[name] = _scalar(value, name, what)
    return tuple(sorted(items.items()))


def _check_count(name: str, value: Any, low: int) -> None:
    checks.integer(value, name, low=low)


#: The budget kinds (``evalloc.runtime.budget.BUDGETS``, repeated here so that building a
#: configuration stays import-free; tests/experiments/test_config.py checks they agree).
BUDGETS = ("fixed", "adaptive")


def budget_sizes(
    budget: Any, generations: Any, episodes_per_generation: int, total_episodes: Any
) -> tuple[int | None, int]:
    """``(generations, total_episodes)`` of a run, checked and completed.

    Fixed budget: ``generations`` (the paper's 100 when neither is given) and their total, which
    must agree when both are given. Adaptive: ``(None, total_episodes)``; the total is
    required and the generations must not be given (the rule decides them).

    Raises:
        ValueError: in one line, for an unknown budget or counts that contradict it.
    """
    checks.one_of(budget, "budget", BUDGETS)
    _check_count("episodes_per_generation", episodes_per_generation, 1)
    e = int(episodes_per_generation)
    if total_episodes is not None:
        _check_count("total_episodes", total_episodes, 1)
        total_episodes = int(total_episodes)
    if generations is not None:
        _check_count("generations", generations, 1)
        generations = int(generations)
    if budget == "adaptive":
        if total_episodes is None:
            raise ValueError(
                "budget 'adaptive' needs total_episodes (--total-episodes N), the run's "
                "on-line episodes that the rule divides into generations"
            )
        if generations is not None:
            raise ValueError(
                "budget 'adaptive' decides the generations itself; give total_episodes "
                "and episodes_per_generation (a generation's cap), not generations"
            )
        return None, total_episodes
    if total_episodes is None:
        generations = paper.GENERATIONS if generations is None else generations
        return generations, generations * e
    if generations is None:
        if total_episodes % e:
            raise ValueError(
                f"budget 'fixed' needs total_episodes ({total_episodes:,}) to be a multiple "
                f"of episodes_per_generation ({e:,}); or use --budget adaptive"
            )
        return total_episodes // e, total_episodes
    if generations * e != total_episodes:
        raise ValueError(
            f"total_episodes ({total_episodes:,}) contradicts generations x "
            f"episodes_per_generation ({generations:,} x {e:,}); give one of them"
        )
    return generations, total_episodes


def budget_fields(budget: str, generations: int | None, total_episodes: int | None) -> dict:
    """The budget's part of a configuration's JSON: ``generations`` alone under the fixed
    budget (as before budgets existed, so those runs keep their identity), ``budget``
    and ``total_episodes`` under the adaptive one."""
    if budget == "fixed":
        return {"generations": generations}
    return {"budget": budget, "total_episodes": total_episodes}


def run_options(prior: str | None, prior_params: Any, episode_workers: int) -> dict[str, Any]:
    """The run options as JSON, each only when set, so that configurations written
    before they existed keep their identity (shared by ``RunConfig`` and ``Grid``)."""
    options: dict[str, Any] = {}
    if prior is not None:
        options["prior"] = prior
        options["prior_params"] = dict(prior_params)
    if episode_workers != 1:
        options["episode_workers"] = episode_workers
    return options


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides the numbers of one on-line run.

    Args:
        domain: a name in ``evalloc.domains.DOMAINS`` ("mountain-car", "scheduling").
        searcher: a name known to ``evalloc.searchers.make_searcher`` ("neat", ...).
        allocator: a name in ``evalloc.allocators.ALLOCATORS`` ("uniform", ...).
        seed: the run's seed, a non-negative integer.
        population: candidates per generation, at least 1.
        generations: generations in the run, at least 1.
        episodes_per_generation: the per-generation budget, at least 1.
        champion_episodes: further episodes for the final champion, at least 0.
        searcher_params: keyword arguments for the searcher (JSON scalars).
        allocator_params: keyword arguments for the allocator (JSON scalars).
        prior: a prior hook carried across generations, a name in
            ``evalloc.priors.PRIORS`` ("lineage", "kernel"), or None.
        prior_params: keyword arguments for the prior hook (JSON scalars).
        episode_workers: episodes in flight within a generation (1: the paper's
            sequential loop); with k the allocator chooses with k - 1 picks pending.
        total_episodes: the run's on-line episodes. With ``budget="fixed"`` optional
            (it must then be ``generations x episodes_per_generation``, or gives the
            generations when they are not given); always set afterwards.
        budget: ``"fixed"`` (the paper's protocol: every generation gets
            ``episodes_per_generation``) or ``"adaptive"``
            (:class:`evalloc.runtime.budget.AdaptiveBudget`: ``total_episodes`` in all,
            each generation ended by a rule, ``episodes_per_generation`` its cap; the
            generations follow from the rule, so ``generations`` stays None).

    The options from ``prior`` on enter the configuration's JSON (and so its identity)
    only when they differ from their defaults, so runs without them keep the identity
    they had before these options existed; a fixed budget given as ``total_episodes``
    is the same run, and the same identity, as one given as ``generations``.

    Names are checked against the registries when a grid is validated
    (:func:`evalloc.experiments.execute.validate_configs`), not here, so that building
    configurations stays cheap and import-free.
    """

    domain: str
    searcher: str
    allocator: str
    seed: int
    population: int = paper.POPULATION
    generations: int | None = None  # None: the paper's 100 if fixed, derived if adaptive
    episodes_per_generation: int = paper.EPISODES_PER_GENERATION
    champion_episodes: int = paper.CHAMPION_EPISODES
    searcher_params: Params = field(default=())
    allocator_params: Params = field(default=())
    prior: str | None = None
    prior_params: Params = field(default=())
    episode_workers: int = 1
    total_episodes: int | None = None
    budget: str = "fixed"

    def __post_init__(self) -> None:
        for name in ("domain", "searcher", "allocator"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise ValueError(f"{name} must be a non-empty name, got {value!r}")
        _check_count("seed", self.seed, 0)
        _check_count("population", self.population, 1)
        _check_count("episodes_per_generation", self.episodes_per_generation, 1)
        _check_count("champion_episodes", self.champion_episodes, 0)
        _check_count("episode_workers", self.episode_workers, 1)
        for name in (
            "seed",
            "population",
            "episodes_per_generation",
            "champion_episodes",
            "episode_workers",
        ):
            object.__setattr__(self, name, int(getattr(self, name)))
        generations, total = budget_sizes(
            self.budget, self.generations, self.episodes_per_generation, self.total_episodes
        )
        object.__setattr__(self, "generations", generations)
        object.__setattr__(self, "total_episodes", total)
        if self.prior is not None and (not isinstance(self.prior, str) or not self.prior):
            raise ValueError(f"prior must be a non-empty name or None, got {self.prior!r}")
        if self.prior is None and self.prior_params:
            raise ValueError("prior_params were given without a prior")
        object.__setattr__(self, "prior_params", freeze_params(self.prior_params, "prior"))
        object.__setattr__(
            self, "searcher_params", freeze_params(self.searcher_params, self.searcher)
        )
        object.__setattr__(
            self, "allocator_params", freeze_params(self.allocator_params, self.allocator)
        )

    @property
    def episodes(self) -> int:
        """On-line episodes in the run (generations x episodes per generation under
        the fixed budget)."""
        return int(self.total_episodes)  # type: ignore[arg-type]  # set in __post_init__

    @property
    def max_generations(self) -> int:
        """The most generations the run can make: ``generations`` under the fixed
        budget; under the adaptive one each generation but the last spends at least a
        warm-up of one episode per candidate (``population``), so at most
        ``total_episodes // population``."""
        if self.generations is not None:
            return self.generations
        return max(1, self.episodes // self.population)

    def to_dict(self) -> dict[str, Any]:
        """The configuration as plain JSON data (parameters as objects)."""
        return (
            {
                "domain": self.domain,
                "searcher": self.searcher,
                "searcher_params": dict(self.searcher_params),
                "allocator": self.allocator,
                "allocator_params": dict(self.allocator_params),
                "population": self.population,
                "episodes_per_generation": self.episodes_per_generation,
                "champion_episodes": self.champion_episodes,
                "seed": self.seed,
            }
            | budget_fields(self.budget, self.generations, self.total_episodes)
            | self._options()
        )

    def _options(self) -> dict[str, Any]:
        """The options that enter the JSON only when set (see the class docstring)."""
        return run_options(self.prior, self.prior_params, self.episode_workers)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunConfig:
        """Inverse of :meth:`to_dict`.

        Raises:
            ValueError: for missing or unknown keys, or invalid values.
        """
        known = {
            "domain",
            "searcher",
            "searcher_params",
            "allocator",
            "allocator_params",
            "population",
            "generations",
            "episodes_per_generation",
            "champion_episodes",
            "seed",
            "prior",
            "prior_params",
            "episode_workers",
            "total_episodes",
            "budget",
        }
        unknown = set(data) - known
        if unknown:
            raise ValueError(
                f"unknown run configuration keys {sorted(unknown)}; known: {sorted(known)}"
            )
        try:
            return cls(**{key: data[key] for key in known if key in data})
        except TypeError as err:  # a required key is missing
            raise ValueError(f"incomplete run configuration {dict(data)!r}: {err}") from None

    def canonical_json(self) -> str:
        """The configuration as JSON with sorted keys and no spaces: its identity."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @property
    def digest(self) -> str:
        """Short sha256 of :meth:`canonical_json`."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()[:HASH_LENGTH]

    @property
    def folder_name(self) -> str:
        """A readable slug plus :attr:`digest`, e.g. ``mountain-car_neat_softmax_s3_1a2b3c4d5e``."""
        slug = "_".join(
            _slug(part) for part in (self.domain, self.searcher, self.allocator, f"s{self.seed}")
        )
        return f"{slug}_{self.digest}"

    def seeds(self) -> tuple[np.random.Generator, int]:
        """The searcher's generator and the on-line loop's integer seed.

        Both come from ``SeedSequence(seed).spawn(2)``, so they are independent of each
        other and the same on every machine and backend.
        """
        searcher_seq, loop_seq = np.random.SeedSequence(self.seed).spawn(2)
        loop_seed = int(loop_seq.generate_state(1, dtype=np.uint64)[0])
        return np.random.default_rng(searcher_seq), loop_seed


def _slug(text: str) -> str:
    """Lower-case letters, digits, dots and dashes only: safe in any file system."""
    return re.sub(r"[^a-z0-9.-]+", "-", text.lower()).strip("-") or "x"
