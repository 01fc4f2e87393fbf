"""Compile every numba kernel once, ahead of the first real run.

evalloc's hot paths (the domains' episode kernels, the network forward pass, the
allocators' rules) are numba functions cached on disk (``cache=True``): the first
process after an install compiles them, several seconds of CPU, and every later
process loads them in a fraction of that. :func:`warm_up` (``evalloc warm-up``) does
that first compilation on purpose, by running each kernel once on a tiny input, so
that no timed or interactive run pays for it: the domains' kernels, every allocator's
rule, and the compiled generation loop (:class:`evalloc.runtime.compiled.
GenerationRunner`) for every allocator with a compiled rule in every domain it serves,
which numba compiles once per rule and domain. ``benchmarks/warm_start.py`` measures
that a run in a later process then compiles nothing.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np


def warm_up(report: Callable[[str, float], None] | None = None) -> dict[str, float]:
    """Run every compiled kernel once, so that numba compiles (or loads) and caches it.

    Args:
        report: called as ``report(what, cpu_seconds)`` after each part.

    Returns:
        CPU seconds per part, e.g. ``{"domain mountain-car": 3.1, "allocator ie": 0.4}``.
    """
    from evalloc.allocators import ALLOCATORS, Prior, make_allocator
    from evalloc.domains import DOMAINS, get_domain
    from evalloc.networks import linear_n_params, linear_network
    from evalloc.runtime.compiled import (
        COMPILED_DOMAINS,
        GenerationRunner,
    )

    seconds: dict[str, float] = {}

    def timed(what: str, work: Callable[[], object]) -> None:
        began = time.process_time()
        work()
        seconds[what] = time.process_time() - began
        if report is not None:
            report(what, seconds[what])

    rng = np.random.default_rng(0)
    for name in DOMAINS:
        domain = get_domain(name)

        def episodes(domain: object = domain) -> None:
            n_in, n_out = domain.n_inputs, domain.n_outputs  # type: ignore[attr-defined]
            net = linear_network(np.zeros(linear_n_params(n_in, n_out)), n_in, n_out)
            starts = domain.draw_starts(rng, 2)  # type: ignore[attr-defined]
            domain.episode(net, starts[0])  # type: ignore[attr-defined]
            domain.episodes(net, starts)  # type: ignore[attr-defined]
            vec = domain.make_vec(2)  # type: ignore[attr-defined]
            observations, _ = vec.reset(seed=0)
            domain.act_batch(net, observations)  # type: ignore[attr-defined]

        timed(f"domain {name}", episodes)
    for name in ALLOCATORS:

        def generation(name: str = name) -> None:
            for prior in (None, Prior(mean=np.zeros(3), std=np.ones(3))):
                alloc = make_allocator(name, **({"tau": 1.0} if name == "softmax" else {}))
                alloc.start(3, 12, prior=prior)
                for _ in range(12):
                    i = alloc.select(rng)
                    alloc.observe(i, float(rng.normal()))

        timed(f"allocator {name}", generation)
    for domain_name in DOMAINS:
        domain = get_domain(domain_name)
        if type(domain) not in COMPILED_DOMAINS:
            continue
        n_in, n_out = domain.n_inputs, domain.n_outputs
        nets = [linear_network(rng.normal(size=linear_n_params(n_in, n_out)), n_in, n_out)
                for _ in range(3)]  # fmt: skip
        for name in ALLOCATORS:
            alloc = make_allocator(name, **({"tau": 1.0} if name == "softmax" else {}))
            alloc.start(3, 12)
            if GenerationRunner(domain).supports(nets, alloc, 12):  # a compiled rule
                loop = partial(_generation_loop, domain, nets, alloc, rng)
                timed(f"generation loop {domain_name} {name}", loop)
        timed(f"episode replays {domain_name}", partial(_replays, domain, nets, rng))
    return seconds


def _generation_loop(domain: Any, nets: list[Any], alloc: Any, rng: np.random.Generator) -> None:
    """A tiny generation through the compiled loop (with and without a prior), and the
    allocator's replay, for benchmarks/protocol_speed.py."""
    from evalloc.allocators import Prior
    from evalloc.runtime.compiled import GenerationRunner, replay_allocation

    for prior in (None, Prior(mean=np.zeros(3), std=np.ones(3))):
        alloc.start(3, 12, prior=prior)
        GenerationRunner(domain)(nets, alloc, domain.draw_starts(rng, 12), rng)
    alloc.start(3, 12)
    replay_allocation(alloc, rng.normal(size=12), rng)


def _replays(domain: Any, nets: list[Any], rng: np.random.Generator) -> None:
    """The episodes of the compiled loop alone, one and two at a time."""
    from evalloc.runtime.compiled import replay_episodes

    starts = domain.draw_starts(rng, 4)
    for lanes in (False, True):
        replay_episodes(domain, nets, starts, np.arange(4) % 3, lanes)
