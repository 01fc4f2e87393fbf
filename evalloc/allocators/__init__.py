"""Evaluation allocators: which candidate of a generation runs the next episode.

The contract is in :mod:`evalloc.allocators.base`; each allocator of Whiteson and
Stone (GECCO 2006) has its own module, and so has each allocator beyond the paper
(MOSS and Ada-UCB, the online knowledge gradient, Thompson sampling, the Kalman
knowledge gradient over correlated candidates, and interval estimation with moderated
deviations). :data:`ALLOCATORS` maps short names to
classes so that a command line or a config file can name them::

    alloc = make_allocator("ie", alpha=20)
    alloc = make_allocator("softmax", tau=50)
"""

from __future__ import annotations

import inspect
from typing import Any

from evalloc.allocators.base import (
    Estimates,
    EvaluationAllocator,
    Prior,
    RunningStats,
    WarmUpAllocator,
)
from evalloc.allocators.epsilon_greedy import EpsilonGreedy
from evalloc.allocators.interval_estimation import IntervalEstimation
from evalloc.allocators.kalman import KalmanKnowledgeGradient
from evalloc.allocators.knowledge_gradient import KnowledgeGradient
from evalloc.allocators.moderated import ModeratedIntervalEstimation
from evalloc.allocators.moss import MOSS, AdaUCB
from evalloc.allocators.softmax import Softmax
from evalloc.allocators.thompson import ThompsonSampling
from evalloc.allocators.uniform import Uniform
from evalloc.core import checks

ALLOCATORS: dict[str, type[EvaluationAllocator]] = {
    cls.name: cls
    for cls in (
        Uniform,
        EpsilonGreedy,
        Softmax,
        IntervalEstimation,
        MOSS,
        AdaUCB,
        KnowledgeGradient,
        ThompsonSampling,
        KalmanKnowledgeGradient,
        ModeratedIntervalEstimation,
    )
}


def allocator_params(name: str) -> dict[str, inspect.Parameter]:
    """The constructor parameters of the allocator registered as ``name``."""
    cls = _lookup(name)
    params = inspect.signature(cls.__init__).parameters
    return {k: p for k, p in params.items() if k != "self"}


def make_allocator(name: str, **params: Any) -> EvaluationAllocator:
    """The allocator registered as ``name``, built with ``params``.

    Args:
        name: a key of :data:`ALLOCATORS`: {names}.
        **params: its constructor arguments, e.g. ``tau=50`` for softmax.

    Returns:
        A new allocator.

    Raises:
        ValueError: for an unknown name, an unknown or missing parameter, or a value
            the allocator does not allow; the message lists what is allowed.
    """
    cls = _lookup(name)
    checks.keywords(f"allocator {name!r}", params, allocator_params(name))
    return cls(**params)


# The names are filled in from the registry, so help(make_allocator) lists every
# allocator, including ones added later.
make_allocator.__doc__ = (make_allocator.__doc__ or "").replace(
    "{names}", ", ".join(f'"{n}"' for n in ALLOCATORS)
)


def _lookup(name: str) -> type[EvaluationAllocator]:
    try:
        return ALLOCATORS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown allocator {name!r}; known: {', '.join(sorted(ALLOCATORS))}"
        ) from None


__all__ = [
    "ALLOCATORS",
    "MOSS",
    "AdaUCB",
    "EpsilonGreedy",
    "Estimates",
    "EvaluationAllocator",
    "IntervalEstimation",
    "KalmanKnowledgeGradient",
    "KnowledgeGradient",
    "ModeratedIntervalEstimation",
    "Prior",
    "RunningStats",
    "Softmax",
    "ThompsonSampling",
    "Uniform",
    "WarmUpAllocator",
    "allocator_params",
    "make_allocator",
]
