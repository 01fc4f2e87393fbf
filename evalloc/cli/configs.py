"""What an ``evalloc`` command line asks for: the run configuration of ``evalloc run``
and the grid of ``evalloc grid``, built from the parsed arguments.

Both read the paper's settings from :mod:`evalloc.paper` alike, so one experiment gets
one identity (and one folder) whichever command made it. Refusals the parser could not
make itself (a parameter for a component that is not run, an unreadable --spec) are a
:class:`UsageError`: one line, status 2, before the first episode.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

from evalloc import paper
from evalloc.paper import SIZES as PAPER_SIZES

if TYPE_CHECKING:
    from evalloc.experiments.config import RunConfig
    from evalloc.experiments.grid import Grid


class UsageError(ValueError):
    """An invalid command line the parser could not catch itself."""


def parse_value(text: str) -> Any:
    """A parameter value: int, float, bool, none, a comma-separated list, or the text."""
    if "," in text:
        return tuple(parse_value(part) for part in text.split(",") if part)
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        pass
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    return text


def parse_assignment(text: str) -> tuple[str | None, str, Any]:
    """``[component.]key=value`` -> ``(component or None, key, value)``."""
    if "=" not in text:
        raise UsageError(f"parameters are key=value (or component.key=value), got {text!r}")
    key, value = text.split("=", 1)
    component, _, key = key.rpartition(".")
    if not key:
        raise UsageError(f"a parameter needs a name before '=', got {text!r}")
    return (component or None), key, parse_value(value)


def budget_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The RunConfig fields of the budget flags (:func:`evalloc.cli.parser.build_parser`'s
    ``--budget`` and ``--total-episodes``), only those given."""
    given = {"budget": args.budget, "total_episodes": args.total_episodes}
    return {k: v for k, v in given.items() if v is not None}


def option_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The RunConfig fields of the run options (``--prior``, ``--prior-param``,
    ``--episode-workers``)."""
    prior_params: dict[str, Any] = {}
    for component, key, value in map(parse_assignment, args.prior_param):
        if component is not None:
            raise UsageError(f"--prior-param {component}.{key}: give KEY=VALUE")
        prior_params[key] = value
    if prior_params and args.prior is None:
        raise UsageError("--prior-param needs --prior NAME")
    return {
        "prior": args.prior,
        "prior_params": prior_params,
        "episode_workers": args.episode_workers,
    }


def given_sizes(args: argparse.Namespace) -> dict[str, Any]:
    """The size flags (the keys of :data:`evalloc.paper.SIZES`) that have a value: given
    on the command line or defaulted by the parser. Those left None are decided later,
    by the grid's spec, the preset or the budget."""
    values = {key: getattr(args, key) for key in PAPER_SIZES}
    return {key: value for key, value in values.items() if value is not None}


def _run_params(kind: str, name: str, domain: str, flag: str, assignments: list[str]) -> dict:
    """The parameters of the run's searcher or allocator (``kind``) ``name``: the paper's
    settings as a grid records them (:func:`evalloc.paper.recorded_settings`), so that this
    run and the same run of a grid have one identity (one folder), with the ``flag``
    assignments (KEY=VALUE, or NAME.KEY=VALUE naming this run's own) over them."""
    params = paper.recorded_settings(name, domain)
    for component, key, value in map(parse_assignment, assignments):
        if component not in (None, name):
            raise UsageError(f"{flag} {component}.{key}: this run's {kind} is {name}")
        params[key] = value
    return params


def run_from_args(args: argparse.Namespace) -> RunConfig:
    """The configuration ``evalloc run`` asks for.

    Raises:
        UsageError: for a parameter given wrongly or to another component.
        ValueError: for values the configuration refuses.
    """
    from evalloc.experiments.config import RunConfig, freeze_params

    allocator_params = _run_params("allocator", args.allocator, args.domain, "--param", args.param)
    searcher_params = _run_params(
        "searcher", args.searcher, args.domain, "--searcher-param", args.searcher_param
    )
    options = option_fields(args)
    return RunConfig(
        domain=args.domain,
        searcher=args.searcher,
        allocator=args.allocator,
        seed=args.seed,
        **given_sizes(args),  # no --generations: the paper's 100, or the adaptive rule's
        searcher_params=freeze_params(searcher_params, args.searcher),
        allocator_params=freeze_params(allocator_params, args.allocator),
        prior=options["prior"],
        prior_params=freeze_params(options["prior_params"], "prior"),
        episode_workers=options["episode_workers"],
        **budget_fields(args),
    )


def grid_from_args(args: argparse.Namespace) -> Grid:
    """The grid ``evalloc grid`` asks for: from its --spec file with the size and option
    flags over it, or from the flags, whose components get the paper's settings for
    each domain unless --param or --searcher-param name theirs.

    Raises:
        UsageError: for an unreadable --spec, flags it contradicts, or a parameter
            given wrongly or to a component the grid does not run.
        ValueError: for values the grid refuses.
    """
    from evalloc.experiments.config import freeze_params
    from evalloc.experiments.grid import Component, Grid, seed_list

    given = given_sizes(args)
    if args.spec is not None:
        if (
            args.domain
            or args.searcher
            or args.allocator
            or args.param
            or args.searcher_param
            or args.seeds
        ):
            raise UsageError("--spec describes the whole grid; give sizes only (or drop --spec)")
        try:
            data = json.loads(Path(args.spec).read_text())
        except OSError as err:
            raise UsageError(f"cannot read --spec {args.spec}: {err.strerror}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise UsageError(f"--spec {args.spec} is not valid JSON: {err}") from None
        except RecursionError:
            raise UsageError(
                f"--spec {args.spec} is nested too deeply to read (a grid spec is an "
                "object of lists and objects a few levels deep)"
            ) from None
        if isinstance(data, dict):
            set_options = {k: v for k, v in option_fields(args).items() if v not in (None, {}, 1)}
            data = {**data, **given, **set_options, **budget_fields(args)}
        return Grid.from_dict(data)
    domains = tuple(args.domain or paper.DOMAINS)
    searchers = list(args.searcher or [paper.SEARCHER])
    allocators = list(args.allocator or paper.ALLOCATORS)

    def components(names: list[str], assignments: list[str], flag: str) -> tuple[Component, ...]:
        overrides: dict[str, dict[str, Any]] = {n: {} for n in names}
        for component, key, value in map(parse_assignment, assignments):
            if component is None:
                if len(names) != 1:
                    raise UsageError(f"{flag} {key}=...: say which one, e.g. {names[0]}.{key}=...")
                component = names[0]
            if component not in overrides:
                raise UsageError(
                    f"{flag} {component}.{key}: {component} is not in this grid "
                    f"({', '.join(names)})"
                )
            overrides[component][key] = value
        return tuple(
            Component(
                n,
                domain_params=tuple((d, freeze_params(overrides[n], n)) for d in domains),
            )
            for n in names
        )

    return Grid(
        domains=domains,
        searchers=components(searchers, args.searcher_param, "--searcher-param"),
        allocators=components(allocators, args.param, "--param"),
        seeds=seed_list(args.seeds or paper.RUNS),
        **{k: given.get(k, v) for k, v in PAPER_SIZES.items() if k != "generations"},
        generations=given.get("generations"),  # None: the paper's 100, or the rule's
        **option_fields(args),
        **budget_fields(args),
    )
