"""Priors from parentage, for NEAT: children inherit their parents' estimates.

A child inherits the mean of its parents (crossover: the average of both) shrunk
toward the generation mean by a *heritability* ``h`` estimated by regressing children's
estimates on their parents' (the breeder's equation, offspring-parent regression;
Falconer and Mackay 1996, ch. 10), with the regression's residual spread as its
uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from evalloc.core import checks
from evalloc.core.kernels import KERNELS, kernel_correlation
from evalloc.core.protocols import HasDistances, HasLineage, Searcher
from evalloc.core.records import CorrelatedPrior, Estimates, Prior
from evalloc.priors.calibration import PriorCalibration, estimate_noise_var


def lineage_prior(
    parents: Sequence[Sequence[int]],
    previous: Estimates,
    heritability: float,
    residual_std: float,
) -> Prior:
    """Children's prior from their parents' estimates (NEAT's crossover and mutation).

    A child with parents P has prior mean ``g + h (mean_P - g)``, where ``mean_P`` is
    the average of its parents' estimated means (one parent for a mutation or a copy,
    two for crossover), ``g`` the previous generation's mean of the estimated means
    and ``h`` the heritability: regression toward the mean (the breeder's equation).
    Its std is ``sqrt(h^2 sem_P^2 + residual_std^2)``: the parents' own uncertainty
    plus the spread of children around the regression line. A child with no
    evaluated parent gets the generation mean and the population spread.

    Args:
        parents: per child, the indices of its parents in the previous generation.
        previous: the previous generation's estimates.
        heritability: ``h`` in [0, 1].
        residual_std: spread of children about the regression line, >= 0.

    Returns:
        The prior, one entry per child.
    """
    h = checks.probability(heritability, "heritability")
    r = checks.real(residual_std, "residual_std", low=0.0)
    seen = previous.count > 0
    if not seen.any():
        raise ValueError("the previous generation has no evaluated candidate to inherit from")
    g = float(np.mean(previous.mean[seen]))
    spread = float(np.std(previous.mean[seen])) if seen.sum() > 1 else r
    sem2 = estimate_noise_var(previous)
    mean = np.empty(len(parents))
    std = np.empty(len(parents))
    n_prev = previous.count.shape[0]
    for c, ps in enumerate(parents):
        if any(not 0 <= p < n_prev for p in ps):
            raise ValueError(
                f"child {c} names parent indices {tuple(ps)}; the previous generation "
                f"has {n_prev} candidates"
            )
        ok = [p for p in ps if seen[p]]  # unevaluated parents carry no information
        if not ok:
            mean[c], std[c] = g, math.hypot(spread, r)
            continue
        pm = float(np.mean(previous.mean[ok]))
        psem2 = float(np.mean(sem2[ok])) / len(ok)
        mean[c] = g + h * (pm - g)
        std[c] = math.sqrt(h * h * psem2 + r * r)
    return Prior(mean=mean, std=std)


def fit_heritability(
    parent_means: np.ndarray, child_means: np.ndarray, child_noise_var: np.ndarray
) -> tuple[float, float]:
    """Offspring-parent regression: heritability and residual spread.

    Args:
        parent_means: (n,) mid-parent estimated means.
        child_means: (n,) the children's estimated means.
        child_noise_var: (n,) the noise variance of each child's estimate.

    Returns:
        ``(h, residual_std)``: the slope clipped to [0, 1], and the standard deviation
        of children about the line with their measurement noise taken out (>= 0).
    """
    x = np.asarray(parent_means, float)
    y = np.asarray(child_means, float)
    vx = float(np.var(x))
    h = float(np.cov(x, y, bias=True)[0, 1] / vx) if vx > 0 else 0.0
    h = min(max(h, 0.0), 1.0)
    resid = y - y.mean() - h * (x - x.mean())
    var = float(np.mean(resid**2) - np.mean(child_noise_var))
    return h, math.sqrt(max(var, 0.0))


class LineagePrior:
    """Prior hook for NEAT: children inherit their parents' estimates.

    Needs the searcher to expose ``parents(i) -> tuple[int, ...]`` (indices in the
    previous generation of candidate i's parents; empty for a new genome), and, with
    ``correlated=True``, ``distance_matrix() -> (K, K)`` (NEAT's compatibility
    distance) for the kernel correlation of a :class:`CorrelatedPrior`.

    The heritability and the residual spread are re-estimated every generation from
    the previous generation's children and their parents (:func:`fit_heritability`);
    until there is a pair of generations to fit, ``heritability`` and the population
    spread are used. The stds are then widened by how far the last prior missed
    (:class:`PriorCalibration`).

    Args:
        heritability: the starting heritability, in [0, 1].
        inflate: multiplies the prior std (> 0); above 1 is more cautious.
        correlated: attach a kernel correlation on genome distance.
        kernel: kernel name for the correlation.
        lengthscale: kernel length scale; ``None`` the median distance.
    """

    def __init__(
        self,
        heritability: float = 0.5,
        inflate: float = 1.0,
        correlated: bool = False,
        kernel: str = "exponential",
        lengthscale: float | None = None,
    ) -> None:
        self.heritability = checks.probability(heritability, "heritability")
        self.residual_std: float | None = None
        self.inflate = checks.real(inflate, "inflate", low=0.0, low_open=True)
        self.correlated = checks.boolean(correlated, "correlated")
        self.kernel = checks.one_of(kernel, "kernel", KERNELS)
        self.lengthscale = lengthscale
        self._last_parents: list[tuple[int, ...]] | None = None
        self._last_parent_estimates: Estimates | None = None
        self.calibration = PriorCalibration()

    def check_compatible(self, searcher: Searcher) -> None:
        """Refuse a searcher this hook cannot read, before any episode.

        Raises:
            ValueError: when the searcher does not know its candidates' parents.
        """
        if not isinstance(searcher, HasLineage):
            raise ValueError(
                f"the lineage prior needs a searcher that knows each candidate's parents "
                f"(NEAT); {type(searcher).__name__} does not (use the kernel prior, "
                "--prior kernel, for CMA-ES, ES and PGPE)"
            )
        if self.correlated and not isinstance(searcher, HasDistances):
            raise ValueError(
                f"a correlated lineage prior needs distance_matrix() on the searcher; "
                f"{type(searcher).__name__} has none"
            )

    def __call__(self, searcher: Searcher, previous: Estimates | None) -> Prior | None:
        self.check_compatible(searcher)
        assert isinstance(searcher, HasLineage)  # for the type checker
        self.calibration.update(previous)
        n = len(searcher.ask())
        parents = [tuple(int(p) for p in searcher.parents(i)) for i in range(n)]
        if previous is not None and self._last_parents is not None:
            self._refit(self._last_parents, self._last_parent_estimates, previous)
        self._last_parents, self._last_parent_estimates = parents, previous
        if previous is None:
            if not self.correlated:
                return None
            return CorrelatedPrior(
                mean=np.zeros(n),
                std=np.ones(n),
                corr=self._corr(searcher),
                known=np.zeros(n, bool),
            )
        residual = self.residual_std
        if residual is None:
            seen = previous.count > 0
            residual = float(np.std(previous.mean[seen])) if seen.sum() > 1 else 0.0
        prior = lineage_prior(parents, previous, self.heritability, residual)
        std = prior.std * self.inflate
        if self.correlated:
            return self.calibration.apply(
                CorrelatedPrior(mean=prior.mean, std=std, corr=self._corr(searcher))
            )
        return self.calibration.apply(Prior(mean=prior.mean, std=std))

    def _refit(
        self, parents: list[tuple[int, ...]], parent_est: Estimates | None, children: Estimates
    ) -> None:
        if parent_est is None:
            return
        pairs = [
            (c, ps)
            for c, ps in enumerate(parents)
            if ps and children.count[c] > 0 and all(parent_est.count[p] > 0 for p in ps)
        ]
        if len(pairs) < 5:
            return
        x = np.array([np.mean(parent_est.mean[list(ps)]) for _, ps in pairs])
        idx = np.array([c for c, _ in pairs])
        y = children.mean[idx]
        noise = estimate_noise_var(children)[idx]
        self.heritability, residual = fit_heritability(x, y, noise)
        # Never below half the children's spread: a fit whose residuals look like pure
        # noise would otherwise make the prior (nearly) certain.
        self.residual_std = max(residual, 0.5 * float(np.std(y)))

    def _corr(self, searcher: Any) -> np.ndarray:
        # check_compatible made sure the searcher has distance_matrix(). NEAT's
        # compatibility distance is not Euclidean, so the kernel matrix may be slightly
        # indefinite: repair it rather than fail mid-run.
        return kernel_correlation(
            np.asarray(searcher.distance_matrix(), float),
            self.kernel,
            self.lengthscale,
            repair=True,
        )
