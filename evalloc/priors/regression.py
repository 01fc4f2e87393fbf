"""Priors from parameter distance, for CMA-ES and the evolution strategies.

Gaussian-process regression (Rasmussen and Williams 2006, Eq. 2.23-2.24) of the
previous generation's estimates on parameter vectors, evaluated at the new candidates.
"""

from __future__ import annotations

import numpy as np

from evalloc.core import checks
from evalloc.core.kernels import KERNELS, euclidean_distances, kernel_correlation, median_distance
from evalloc.core.protocols import Searcher
from evalloc.core.records import CorrelatedPrior, Estimates, Prior
from evalloc.priors.calibration import PriorCalibration, estimate_noise_var


def kernel_regression_prior(
    previous_params: np.ndarray,
    previous: Estimates,
    params: np.ndarray,
    kernel: str = "squared_exponential",
    lengthscale: float | None = None,
) -> Prior:
    """Gaussian-process regression of last generation's estimates on parameters.

    Model: fitness ``f(x) = mu + g(x)``, ``g ~ GP(0, tau^2 k(|x - x'| / l))``; each
    evaluated previous candidate gives ``mean_j = f(x_j) + noise`` with variance
    ``sem_j^2``. ``mu`` is the mean of the estimates, ``tau^2`` their variance less the
    average noise variance (empirical Bayes; at least a quarter of their variance),
    ``l`` the median distance between the
    previous candidates. The prior of a new candidate is the GP posterior at its
    parameters (Rasmussen and Williams 2006, Eq. 2.23-2.24).

    Args:
        previous_params: (m, d) the previous generation's parameter vectors.
        previous: their estimates.
        params: (K, d) this generation's parameter vectors.
        kernel: a key of :data:`KERNELS`.
        lengthscale: ``None`` for the median heuristic.

    Returns:
        The prior for the K new candidates.
    """
    xp = np.atleast_2d(np.asarray(previous_params, float))
    xn = np.atleast_2d(np.asarray(params, float))
    if xp.shape[0] != previous.count.shape[0]:
        raise ValueError(
            f"previous_params has {xp.shape[0]} rows but the estimates cover "
            f"{previous.count.shape[0]} candidates"
        )
    if xp.shape[1] != xn.shape[1]:
        raise ValueError(
            f"parameter vectors differ in length: {xp.shape[1]} before, {xn.shape[1]} now"
        )
    checks.one_of(kernel, "kernel", KERNELS)
    seen = previous.count > 0
    if seen.sum() < 2:
        raise ValueError("kernel regression needs at least two evaluated previous candidates")
    x, y = xp[seen], previous.mean[seen]
    noise = estimate_noise_var(previous)[seen]
    mu = float(y.mean())
    # At least a quarter of the estimates' variance: when the generation's differences
    # look like noise, EB would otherwise declare the function flat and the prior certain.
    tau2 = max(float(np.var(y)) - float(np.mean(noise)), 0.25 * float(np.var(y)), 1e-300)
    ell = median_distance(euclidean_distances(x)) if lengthscale is None else float(lengthscale)
    rho = KERNELS[kernel]
    kxx = tau2 * rho(euclidean_distances(x) / ell) + np.diag(noise)
    kxs = tau2 * rho(euclidean_distances(x, xn) / ell)
    chol = np.linalg.cholesky(kxx + 1e-10 * tau2 * np.eye(x.shape[0]))
    alpha = np.linalg.solve(chol.T, np.linalg.solve(chol, y - mu))
    mean = mu + kxs.T @ alpha  # Eq. (2.23)
    v = np.linalg.solve(chol, kxs)
    var = tau2 - np.sum(v * v, axis=0)  # Eq. (2.24)
    return Prior(mean=mean, std=np.sqrt(np.maximum(var, 0.0)))


class KernelRegressionPrior:
    """Prior hook for CMA-ES and ES: kernel regression on parameter distance.

    Keeps the previous generation's candidates (the parameter vectors ``ask`` returned;
    any candidate ``numpy.ravel`` turns into a vector) and regresses their estimates
    onto this generation's candidates (:func:`kernel_regression_prior`); the stds are
    widened by how far the last prior missed (:class:`PriorCalibration`).

    Args:
        kernel: kernel for the regression (and the correlation).
        lengthscale: ``None`` for the median heuristic.
        inflate: multiplies the prior std (> 0).
        correlated: attach the kernel correlation between this generation's
            candidates (a :class:`CorrelatedPrior`).
    """

    def __init__(
        self,
        kernel: str = "squared_exponential",
        lengthscale: float | None = None,
        inflate: float = 1.0,
        correlated: bool = False,
    ) -> None:
        self.kernel = checks.one_of(kernel, "kernel", KERNELS)
        self.lengthscale = lengthscale
        self.inflate = checks.real(inflate, "inflate", low=0.0, low_open=True)
        self.correlated = checks.boolean(correlated, "correlated")
        self._previous_params: np.ndarray | None = None
        self.calibration = PriorCalibration()

    def check_compatible(self, searcher: Searcher) -> None:
        """Refuse a searcher this hook cannot read, before any episode.

        Raises:
            ValueError: when the candidates are not parameter vectors.
        """
        self._parameters(searcher)

    def _parameters(self, searcher: Searcher) -> np.ndarray:
        """The candidates of ``searcher.ask()`` as rows of parameters."""
        try:
            return np.array([np.ravel(np.asarray(c, dtype=np.float64)) for c in searcher.ask()])
        except (TypeError, ValueError):
            raise ValueError(
                f"the kernel prior needs candidates that are parameter vectors (CMA-ES, ES, "
                f"PGPE); {type(searcher).__name__}'s are not (use the lineage prior, "
                "--prior lineage, for NEAT)"
            ) from None

    def __call__(self, searcher: Searcher, previous: Estimates | None) -> Prior | None:
        self.calibration.update(previous)
        params = self._parameters(searcher)
        last, self._previous_params = self._previous_params, params
        n = params.shape[0]
        corr = None
        if self.correlated:
            d = euclidean_distances(params)
            corr = kernel_correlation(d, self.kernel, self.lengthscale, repair=True)
        if previous is None or last is None:
            if corr is None:
                return None
            return CorrelatedPrior(
                mean=np.zeros(n), std=np.ones(n), corr=corr, known=np.zeros(n, bool)
            )
        prior = kernel_regression_prior(last, previous, params, self.kernel, self.lengthscale)
        std = prior.std * self.inflate
        if corr is not None:
            return self.calibration.apply(CorrelatedPrior(mean=prior.mean, std=std, corr=corr))
        return self.calibration.apply(Prior(mean=prior.mean, std=std))
