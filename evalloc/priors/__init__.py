"""Priors carried across generations: what a generation's parents tell its allocator.

The paper's allocators treat every generation as a fresh bandit (Whiteson and Stone,
GECCO 2006, Section 3): each candidate gets a mandatory first episode and nothing is
known about it before. But a generation's candidates are the children of the last
one's, whose fitness the allocator has just estimated. A *prior hook* turns that into a
:class:`~evalloc.core.records.Prior` for the next generation:

- :class:`LineagePrior` (NEAT, :mod:`evalloc.priors.lineage`): children inherit their
  parents' estimates through an offspring-parent regression;
- :class:`KernelRegressionPrior` (CMA-ES, ES, :mod:`evalloc.priors.regression`):
  Gaussian-process regression on parameter distance;
- both widened by how far they missed (:mod:`evalloc.priors.calibration`).

A hook is a callable ``hook(searcher, previous_estimates_or_None) -> Prior | None``, as
:func:`evalloc.runtime.run_online` takes it; :data:`PRIORS` names them for the command
line. The allocators that read priors derive from
:class:`evalloc.allocators.prior_aware.PriorAwareAllocator`.
"""

from __future__ import annotations

import inspect
from typing import Any

from evalloc.core import checks
from evalloc.core.kernels import KERNELS, check_psd, euclidean_distances, kernel_correlation
from evalloc.core.records import CorrelatedPrior, Prior
from evalloc.priors.calibration import PriorCalibration, estimate_noise_var, pooled_noise_var
from evalloc.priors.lineage import LineagePrior, fit_heritability, lineage_prior
from evalloc.priors.regression import KernelRegressionPrior, kernel_regression_prior

#: Prior hooks by name (``evalloc run --prior NAME``): name -> class.
PRIORS: dict[str, type] = {"lineage": LineagePrior, "kernel": KernelRegressionPrior}


def make_prior(name: str, **params: Any) -> Any:
    """The prior hook registered as ``name``, built with ``params``.

    Raises:
        ValueError: for an unknown name or a parameter the hook rejects.
    """
    if name not in PRIORS:
        raise ValueError(f"unknown prior {name!r}; known: {', '.join(PRIORS)}")
    hook = PRIORS[name]
    accepted = {
        key: p
        for key, p in inspect.signature(hook).parameters.items()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
    }
    checks.keywords(f"prior {name!r}", params, accepted)
    try:
        return hook(**params)
    except TypeError as err:
        allowed = checks.parameter_list(accepted)
        raise ValueError(f"prior {name!r}: {err}; allowed: {allowed}") from None


__all__ = [
    "KERNELS",
    "PRIORS",
    "CorrelatedPrior",
    "KernelRegressionPrior",
    "LineagePrior",
    "Prior",
    "PriorCalibration",
    "check_psd",
    "estimate_noise_var",
    "euclidean_distances",
    "fit_heritability",
    "kernel_correlation",
    "kernel_regression_prior",
    "lineage_prior",
    "make_prior",
    "pooled_noise_var",
]
