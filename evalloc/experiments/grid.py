"""Grids of runs: domains x searchers x allocators (with parameters) x seeds.

A :class:`Grid` expands into :class:`~evalloc.experiments.config.RunConfig` objects,
seed-major (every method's seed 0, then every method's seed 1, ...), so that a grid
stopped part-way has results balanced across methods and a pool of workers meets runs
of all kinds together.

Parameters can depend on the domain, as the paper's do (section 5: softmax's tau is
50 in mountain car and 500 in scheduling; NEAT's weight mutation power 0.005 and 0.5,
Appendix A). :func:`paper_protocol` is the paper's experiment; :func:`reduced_protocol`
the embedded default of ``evalloc reproduce``, small enough for a few minutes on two
cores.

A grid reads from and writes to plain JSON (:meth:`Grid.from_dict`), e.g.::

    {"domains": ["mountain-car"],
     "searchers": ["neat"],
     "allocators": ["uniform", {"name": "softmax", "params": {"tau": 50}}],
     "seeds": 5, "population": 100, "generations": 20,
     "episodes_per_generation": 1000, "champion_episodes": 1000}

A run's budget: ``"generations"`` of ``"episodes_per_generation"`` each (the paper's
fixed budget, the default), or ``"budget": "adaptive"`` with ``"total_episodes"``, where
a rule ends each generation and ``"episodes_per_generation"`` is only its cap
(:class:`evalloc.runtime.budget.AdaptiveBudget`).

``seeds`` is a count (seeds 0..n-1) or a list. Components are a name or an object with
``name``, optional ``params`` and optional ``domain_params`` (``{domain: {...}}``, which
override ``params`` in that domain). Components given by name only get the paper's
settings for the domain (:func:`evalloc.paper.recorded_settings`, which ``evalloc run``
reads too, so a run has the same identity whichever command made it).
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from evalloc import paper
from evalloc.experiments.config import (
    Params,
    RunConfig,
    budget_fields,
    budget_sizes,
    freeze_params,
    run_options,
)

GRID_KEYS = {
    "domains",
    "searchers",
    "allocators",
    "seeds",
    "population",
    "generations",
    "episodes_per_generation",
    "champion_episodes",
    "prior",
    "prior_params",
    "episode_workers",
    "total_episodes",
    "budget",
}


#: The most runs a grid may hold (and so the most seeds per method): a million runs
#: is years of CPU at the paper's sizes, and the list of their configurations alone
#: would take gigabytes. Checked before anything is built.
MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class Component:
    """A searcher or an allocator of a grid, with its parameters.

    Args:
        name: the registry name.
        params: parameters for every domain. ``None`` (the default) means the paper's
            settings (:func:`evalloc.paper.recorded_settings`); ``{}`` means the
            component's own defaults.
        domain_params: per-domain parameters, overriding ``params`` key by key.
    """

    name: str
    params: Params | None = None
    domain_params: tuple[tuple[str, Params], ...] = field(default=())

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a component needs a non-empty name, got {reprlib.repr(self.name)}")
        if self.params is not None:
            object.__setattr__(self, "params", freeze_params(self.params, self.name))
        pairs = dict(self.domain_params)
        object.__setattr__(
            self,
            "domain_params",
            tuple(sorted((d, freeze_params(p, self.name)) for d, p in pairs.items())),
        )

    def params_for(self, domain: str) -> dict[str, Any]:
        """The parameters this component runs with in ``domain``."""
        if self.params is None:
            base = paper.recorded_settings(self.name, domain)
        else:
            base = dict(self.params)
        base.update(dict(self.domain_params).get(domain, ()))
        return base

    @classmethod
    def parse(cls, spec: str | Mapping[str, Any]) -> Component:
        """A component from a name or a ``{"name", "params", "domain_params"}`` object.

        Raises:
            ValueError: for any other shape.
        """
        if isinstance(spec, str):
            return cls(spec)
        if not isinstance(spec, Mapping) or "name" not in spec:
            raise ValueError(
                f"a component is a name or an object with a 'name', got {reprlib.repr(spec)}"
            )
        unknown = set(spec) - {"name", "params", "domain_params"}
        if unknown:
            raise ValueError(
                f"unknown component keys {sorted(unknown)}; allowed: name, params, domain_params"
            )
        domain_params = spec.get("domain_params") or {}
        if not isinstance(domain_params, Mapping):
            raise ValueError(
                f"domain_params must map domains to parameters, got {reprlib.repr(domain_params)}"
            )
        params = spec.get("params")
        return cls(
            name=spec["name"],
            params=None if params is None else freeze_params(params, spec["name"]),
            domain_params=tuple(
                (d, freeze_params(p, spec["name"])) for d, p in domain_params.items()
            ),
        )

    def to_dict(self) -> dict[str, Any]:
        """Inverse of :meth:`parse`."""
        out: dict[str, Any] = {"name": self.name}
        if self.params is not None:
            out["params"] = dict(self.params)
        if self.domain_params:
            out["domain_params"] = {d: dict(p) for d, p in self.domain_params}
        return out


@dataclass(frozen=True)
class Grid:
    """The cross product of domains, searchers, allocators and seeds.

    Args:
        domains: domain names.
        searchers: searcher components.
        allocators: allocator components.
        seeds: the runs' seeds (each method runs once per seed).
        population, generations, episodes_per_generation, champion_episodes: as in
            :class:`~evalloc.experiments.config.RunConfig`, the same for every run;
            so are prior, prior_params, episode_workers, total_episodes and budget.
    """

    domains: tuple[str, ...]
    searchers: tuple[Component, ...]
    allocators: tuple[Component, ...]
    seeds: tuple[int, ...]
    population: int = paper.POPULATION
    generations: int | None = None  # None: the paper's 100 if fixed, derived if adaptive
    episodes_per_generation: int = paper.EPISODES_PER_GENERATION
    champion_episodes: int = paper.CHAMPION_EPISODES
    prior: str | None = None
    prior_params: Params = ()
    episode_workers: int = 1
    total_episodes: int | None = None
    budget: str = "fixed"

    def __post_init__(self) -> None:
        object.__setattr__(self, "prior_params", freeze_params(self.prior_params, "prior"))
        generations, total = budget_sizes(
            self.budget, self.generations, self.episodes_per_generation, self.total_episodes
        )
        object.__setattr__(self, "generations", generations)
        object.__setattr__(self, "total_episodes", total)
        for name in ("domains", "searchers", "allocators", "seeds"):
            values = tuple(getattr(self, name))
            if not values:
                raise ValueError(f"a grid needs at least one entry in {name}")
            object.__setattr__(self, name, values)
        if len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be distinct, got {list(self.seeds)}")
        for component in (*self.searchers, *self.allocators):
            unknown = sorted(set(dict(component.domain_params)) - set(self.domains))
            if unknown:
                raise ValueError(
                    f"{component.name}'s domain_params name {', '.join(map(repr, unknown))}, "
                    f"which this grid does not run; allowed: {', '.join(self.domains)}"
                )
        runs = len(self.domains) * len(self.searchers) * len(self.allocators) * len(self.seeds)
        if runs > MAX_RUNS:
            raise ValueError(
                f"the grid has {runs:,} runs ({len(self.seeds):,} seeds per method); at most "
                f"{MAX_RUNS:,}: lower the seeds (--seeds, --runs)"
            )
        # Builds (and so validates) every configuration once, and refuses duplicates.
        configs = self.configs()
        if len(set(configs)) != len(configs):
            raise ValueError("the grid lists the same run twice (a duplicated component?)")

    def configs(self) -> list[RunConfig]:
        """Every run of the grid, seed-major."""
        return [
            RunConfig(
                domain=domain,
                searcher=searcher.name,
                searcher_params=freeze_params(searcher.params_for(domain), searcher.name),
                allocator=allocator.name,
                allocator_params=freeze_params(allocator.params_for(domain), allocator.name),
                seed=seed,
                population=self.population,
                generations=self.generations,
                episodes_per_generation=self.episodes_per_generation,
                champion_episodes=self.champion_episodes,
                prior=self.prior,
                prior_params=self.prior_params,
                episode_workers=self.episode_workers,
                total_episodes=self.total_episodes,
                budget=self.budget,
            )
            for seed in self.seeds
            for domain in self.domains
            for searcher in self.searchers
            for allocator in self.allocators
        ]

    @property
    def episodes(self) -> int:
        """On-line episodes over the whole grid."""
        return sum(config.episodes for config in self.configs())

    def to_dict(self) -> dict[str, Any]:
        """The grid as JSON data (see the module docstring)."""
        return (
            {
                "domains": list(self.domains),
                "searchers": [s.to_dict() for s in self.searchers],
                "allocators": [a.to_dict() for a in self.allocators],
                "seeds": list(self.seeds),
                "population": self.population,
                "episodes_per_generation": self.episodes_per_generation,
                "champion_episodes": self.champion_episodes,
            }
            | budget_fields(self.budget, self.generations, self.total_episodes)
            | self._options()
        )

    def _options(self) -> dict[str, Any]:
        """The run options, only when set (as in ``RunConfig.to_dict``)."""
        return run_options(self.prior, self.prior_params, self.episode_workers)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Grid:
        """A grid from JSON data (see the module docstring).

        Raises:
            ValueError: for unknown keys or invalid values.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"a grid is a JSON object, got {type(data).__name__}")
        unknown = set(data) - GRID_KEYS
        if unknown:
            raise ValueError(f"unknown grid keys {sorted(unknown)}; allowed: {sorted(GRID_KEYS)}")
        missing = {"domains", "searchers", "allocators", "seeds"} - set(data)
        if missing:
            raise ValueError(f"a grid needs {sorted(missing)}")
        counts = {
            k: data[k]
            for k in GRID_KEYS - {"domains", "searchers", "allocators", "seeds"}
            if k in data
        }
        return cls(
            domains=tuple(_names(data["domains"], "domains")),
            searchers=tuple(Component.parse(s) for s in _list(data["searchers"], "searchers")),
            allocators=tuple(Component.parse(a) for a in _list(data["allocators"], "allocators")),
            seeds=seed_list(data["seeds"]),
            **counts,
        )


def seed_list(seeds: int | Sequence[int]) -> tuple[int, ...]:
    """Seeds ``0 .. n - 1`` for a count, or the given list.

    Raises:
        ValueError: for a non-positive count or a non-list.
    """
    if isinstance(seeds, bool):
        raise ValueError(f"seeds must be a count or a list of integers, got {reprlib.repr(seeds)}")
    if isinstance(seeds, int):
        if seeds < 1:
            raise ValueError(f"the number of seeds must be >= 1, got {seeds}")
        if seeds > MAX_RUNS:
            raise ValueError(
                f"the number of seeds must be at most {MAX_RUNS:,} (runs per method), got "
                f"{_large(seeds)}"
            )
        return tuple(range(seeds))
    return tuple(_list(seeds, "seeds"))


def _large(n: int) -> str:
    """``n`` with thousands separators, or its order of magnitude when it is huge."""
    return f"{n:,}" if n < 10**18 else f"about 10^{math.floor(math.log10(n))}"


def _list(value: Any, what: str) -> list[Any]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise ValueError(f"{what} must be a list, got {reprlib.repr(value)}")
    return list(value)


def _names(value: Any, what: str) -> list[str]:
    names = _list(value, what)
    if not all(isinstance(n, str) for n in names):
        raise ValueError(f"{what} must be a list of names, got {reprlib.repr(value)}")
    return names


def paper_protocol(
    searchers: Sequence[str | Component] = (paper.SEARCHER,),
    runs: int = paper.RUNS,
    generations: int = paper.GENERATIONS,
    episodes_per_generation: int = paper.EPISODES_PER_GENERATION,
    population: int = paper.POPULATION,
    champion_episodes: int = paper.CHAMPION_EPISODES,
) -> Grid:
    """The paper's experiment (section 5): both domains, the four allocators.

    Defaults are the paper's (:mod:`evalloc.paper`): population 100, 10,000 episodes
    per generation, 100 generations, 25 runs per method, champions scored over 1,000
    further episodes; epsilon 0.25, tau 50 (mountain car) and 500 (scheduling), alpha 20.

    Args:
        searchers: the policy-search methods (the paper: NEAT only).
        runs: runs (seeds) per method.
        generations, episodes_per_generation, population, champion_episodes: the
            protocol's sizes.

    Returns:
        The grid.
    """
    return Grid(
        domains=paper.DOMAINS,
        searchers=tuple(s if isinstance(s, Component) else Component(s) for s in searchers),
        allocators=tuple(Component(a) for a in paper.ALLOCATORS),
        seeds=seed_list(runs),
        population=population,
        generations=generations,
        episodes_per_generation=episodes_per_generation,
        champion_episodes=champion_episodes,
    )


def reduced_protocol(searchers: Sequence[str | Component] = (paper.SEARCHER,)) -> Grid:
    """The paper's experiment at a size that finishes in a few minutes on two cores
    (:data:`evalloc.paper.REDUCED`)."""
    return paper_protocol(searchers=searchers, **paper.REDUCED)
