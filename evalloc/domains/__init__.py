"""The paper's two domains (Whiteson and Stone 2006, Sec. 4), each as a gymnasium Env, a
natively vectorized VectorEnv and a compiled episode kernel with the same semantics.

Importing this package (``import evalloc`` does) registers the gymnasium ids
``evalloc/MountainCar-v0`` and ``evalloc/ServerJobScheduling-v0`` with both an
``entry_point`` (``gymnasium.make``) and a ``vector_entry_point``
(``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``).

Example:
    >>> import numpy as np
    >>> from evalloc.domains import get_domain
    >>> domain = get_domain("scheduling")
    >>> starts = domain.draw_starts(np.random.default_rng(0), 1000)
"""

from __future__ import annotations

import gymnasium

from evalloc.domains.base import Domain, DomainVectorEnv, Policy, run_episode
from evalloc.domains.job_scheduling import JOB_SCHEDULING, ServerJobScheduling
from evalloc.domains.mountain_car import MOUNTAIN_CAR, MountainCar

__all__ = [
    "DOMAINS",
    "Domain",
    "DomainVectorEnv",
    "MountainCar",
    "Policy",
    "ServerJobScheduling",
    "get_domain",
    "run_episode",
]

DOMAINS: dict[str, Domain] = {MOUNTAIN_CAR.name: MOUNTAIN_CAR, JOB_SCHEDULING.name: JOB_SCHEDULING}
"""The domains by name: ``"mountain-car"`` and ``"scheduling"``."""


def get_domain(name: str) -> Domain:
    """The domain registered under ``name`` (a key of :data:`DOMAINS`)."""
    try:
        return DOMAINS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown domain {name!r}; known domains: {sorted(DOMAINS)}") from None


_ENTRY_POINTS = {
    MOUNTAIN_CAR.env_id: "evalloc.domains.mountain_car:MountainCar",
    JOB_SCHEDULING.env_id: "evalloc.domains.job_scheduling:ServerJobScheduling",
}

for _env_id, _prefix in _ENTRY_POINTS.items():
    if _env_id not in gymnasium.registry:  # re-imports must not re-register (and warn)
        gymnasium.register(
            id=_env_id, entry_point=_prefix + "Env", vector_entry_point=_prefix + "VectorEnv"
        )
