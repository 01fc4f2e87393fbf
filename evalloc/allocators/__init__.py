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
        name: a key of :data:`ALLOCATORS` ("uniform", "egreedy", "softmax", "ie").
        **params: its constructor arguments, e.g. ``tau=50`` for softmax.

    Returns:
        A new allocator.

    Raises:
        ValueError: for an unknown name, an unknown or missing parameter, or a value
            the allocator does not allow; the message lists what is allowed.
    """
    cls = _lookup(name)
    allowed = allocator_params(name)
    described = ", ".join(_describe(p) for p in allowed.values()) or "none"
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(
            f"allocator {name!r} has no parameter {', '.join(unknown)}; allowed: {described}"
        )
    missing = [k for k, p in allowed.items() if p.default is p.empty and k not in params]
    if missing:
        raise ValueError(
            f"allocator {name!r} needs {', '.join(missing)} (no default); allowed: {described}"
        )
    return cls(**params)


def _lookup(name: str) -> type[EvaluationAllocator]:
    try:
        return ALLOCATORS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown allocator {name!r}; known: {', '.join(sorted(ALLOCATORS))}"
        ) from None


def _describe(p: inspect.Parameter) -> str:
    return p.name if p.default is p.empty else f"{p.name}={p.default!r}"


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
