"""Policy-search methods behind the ask/tell :class:`~evalloc.searchers.base.Searcher`.

:data:`SEARCHERS` maps short names to where each searcher lives, so that a command line
or a grid of runs can name them; :func:`make_searcher` builds one sized for a domain::

    neat = make_searcher("neat", get_domain("mountain-car"), 100, rng)
    cma = make_searcher("cma", domain, 50, rng, sigma0=0.5)

- ``neat``: NEAT with the paper's settings (:mod:`evalloc.searchers.neat`);
- ``cma``: CMA-ES on pycma over a linear or MLP policy (:mod:`evalloc.searchers.cma`,
  the ``cma`` extra);
- ``es``: an antithetic evolution strategy in torch (:mod:`evalloc.searchers.es`, the
  ``torch`` extra);
- ``pgpe``: PGPE with adapted per-parameter sigma and ClipUp, in torch
  (:mod:`evalloc.searchers.pgpe`, the ``torch`` extra);
- :class:`~evalloc.searchers.asktell.AskTellSearcher`: any ask/tell optimizer (not
  named here: it wraps an optimizer object the caller builds).

A searcher's module is imported only when one is made, so optional libraries are
needed only by the searchers that use them.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from evalloc import paper
from evalloc.core import checks
from evalloc.core.extras import require
from evalloc.searchers.asktell import AskTellSearcher
from evalloc.searchers.base import HasDistances, HasLineage, Searcher, ranked_fitness


@dataclass(frozen=True)
class SearcherEntry:
    """Where a named searcher lives and what it needs.

    Attributes:
        name: the registry key.
        module: the module that defines it (imported on first use).
        attribute: the class in that module; constructed as
            ``cls(n_inputs, n_outputs, rng=rng, population=population, **params)``.
        extra: the optional extra that installs its libraries (None: the core).
        requires: the top-level modules the extra provides.
        summary: one line for ``evalloc --help`` and error messages.
    """

    name: str
    module: str
    attribute: str
    extra: str | None
    requires: tuple[str, ...]
    summary: str

    def load(self) -> Callable[..., Searcher]:
        """The searcher class, importing its module (typed as what it builds: the
        classes' constructors differ, the ``Searcher`` contract has none).

        Raises:
            MissingExtraError: naming the extra to install when a library it needs is
                missing.
        """
        for required in self.requires:
            require(required, self.extra or "", f"the {self.name!r} searcher ({self.summary})")
        cls: Callable[..., Searcher] = getattr(importlib.import_module(self.module), self.attribute)
        return cls


SEARCHERS: dict[str, SearcherEntry] = {
    entry.name: entry
    for entry in (
        SearcherEntry(
            "neat", "evalloc.searchers.neat", "NEAT", None, (), "NEAT with the paper's settings"
        ),
        SearcherEntry(
            "cma",
            "evalloc.searchers.cma",
            "CMAES",
            "cma",
            ("cma",),
            "CMA-ES (pycma), linear or MLP policy",
        ),
        SearcherEntry(
            "es",
            "evalloc.searchers.es",
            "EvolutionStrategy",
            "torch",
            ("torch",),
            "antithetic evolution strategy with a torch optimizer",
        ),
        SearcherEntry(
            "pgpe",
            "evalloc.searchers.pgpe",
            "PGPE",
            "torch",
            ("torch",),
            "PGPE: symmetric sampling, adapted per-parameter sigma, ClipUp",
        ),
    )
}


def searcher_params(name: str) -> dict[str, inspect.Parameter]:
    """The parameters ``make_searcher(name, ...)`` accepts beyond the domain's sizes.

    Raises:
        ValueError: for an unknown name, or a missing extra.
    """
    cls = _lookup(name).load()
    if name == "neat":
        from evalloc.searchers.neat import NEATConfig

        fields = NEATConfig.__dataclass_fields__
        return {
            f: inspect.Parameter(f, inspect.Parameter.KEYWORD_ONLY, default=fields[f].default)
            for f in fields
        }
    fixed = {"self", "n_inputs", "n_outputs", "rng", "population"}
    params = inspect.signature(cls.__init__).parameters
    return {k: p for k, p in params.items() if k not in fixed}


def make_searcher(
    name: str, domain: Any, population: int, rng: np.random.Generator, **params: Any
) -> Searcher:
    """A named searcher sized for ``domain``'s network inputs and outputs.

    Args:
        name: a key of :data:`SEARCHERS`.
        domain: anything with ``n_inputs``, ``n_outputs`` and ``name``. NEAT starts from
            the paper's settings for the paper's domains (:data:`evalloc.paper.SETTINGS`:
            weight mutation power 0.005 in mountain car, 0.5 in scheduling) and its
            general defaults elsewhere; ``params`` override them.
        population: candidates per generation.
        rng: the searcher's only source of randomness.
        **params: NEAT: fields of :class:`~evalloc.searchers.neat.NEATConfig`; the
            others: keyword arguments of their constructors.

    Raises:
        ValueError: for an unknown name or parameter, a domain that is not a domain
            object (a name, say: use ``evalloc.domains.get_domain(name)``), a bad
            population, a ``rng`` that is not a ``numpy.random.Generator``, or a value
            the searcher rejects.
        MissingExtraError: (an ImportError) when the searcher's optional extra is not
            installed; the message names it.
    """
    entry = _lookup(name)
    for attribute in ("n_inputs", "n_outputs"):
        if not hasattr(domain, attribute):
            raise ValueError(
                "domain must be a domain object with n_inputs and n_outputs "
                f"(evalloc.domains.get_domain(name)), got {domain!r}"
            )
    population = checks.integer(population, "population", low=1)
    checks.generator(rng)
    cls = entry.load()
    checks.keywords(f"searcher {name!r}", params, searcher_params(name))
    if name == "neat":
        from evalloc.searchers.neat import NEATConfig

        settings = {**paper.settings("neat", getattr(domain, "name", "")), **params}
        return cls(
            domain.n_inputs,
            domain.n_outputs,
            rng=rng,
            config=NEATConfig(**settings),
            population=population,
        )
    return cls(domain.n_inputs, domain.n_outputs, rng=rng, population=population, **params)


def _lookup(name: str) -> SearcherEntry:
    try:
        return SEARCHERS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown searcher {name!r}; known: {', '.join(sorted(SEARCHERS))}"
        ) from None


__all__ = [
    "SEARCHERS",
    "AskTellSearcher",
    "HasDistances",
    "HasLineage",
    "Searcher",
    "SearcherEntry",
    "make_searcher",
    "ranked_fitness",
    "searcher_params",
]
