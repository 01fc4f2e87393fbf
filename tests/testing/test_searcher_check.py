"""check_searcher passes the registry's searchers and names the defect of broken ones."""

from __future__ import annotations

import numpy as np
import pytest

from evalloc.domains import get_domain
from evalloc.networks import linear_network
from evalloc.searchers import Searcher, ranked_fitness
from evalloc.testing import ContractError, check_searcher

DOMAIN = get_domain("mountain-car")
SIZE = DOMAIN.n_inputs * DOMAIN.n_outputs + DOMAIN.n_outputs


class RandomSearch(Searcher):
    """A correct searcher: Gaussian steps around the best candidate told so far."""

    def __init__(self, rng: np.random.Generator, population: int = 6) -> None:
        self.rng, self.population = rng, population
        self.centre = np.zeros(SIZE)
        self.candidates: list[np.ndarray] | None = None

    def ask(self):
        if self.candidates is None:
            self.candidates = [
                self.centre + self.rng.normal(0, 1, SIZE) for _ in range(self.population)
            ]
        return self.candidates

    def tell(self, estimates):
        if np.shape(estimates.mean) != (self.population,):
            raise ValueError(f"tell() needs estimates of {self.population} candidates")
        fitness = ranked_fitness(estimates.mean, estimates.count)
        self.centre = self.candidates[int(np.argmax(fitness))]
        self.candidates = None

    def policy(self, candidate):
        return linear_network(candidate, DOMAIN.n_inputs, DOMAIN.n_outputs)


class NewCandidatesEveryAsk(RandomSearch):
    def ask(self):
        self.candidates = None
        return super().ask()


class GlobalRandom(RandomSearch):
    def __init__(self, rng, population=6):
        super().__init__(np.random.default_rng(), population)  # ignores the given one


class ReadsUnevaluatedMeans(RandomSearch):
    def tell(self, estimates):
        if np.shape(estimates.mean) != (self.population,):
            raise ValueError("wrong length")
        self.centre = self.candidates[int(np.nanargmax(np.nan_to_num(estimates.mean, nan=1e9)))]
        self.candidates = None


class AcceptsAnyLength(RandomSearch):
    def tell(self, estimates):
        if np.shape(estimates.mean) == (self.population,):
            super().tell(estimates)


def test_a_correct_searcher_passes():
    check_searcher(RandomSearch, DOMAIN)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (NewCandidatesEveryAsk, "gave different candidates the second time, before any tell"),
        (GlobalRandom, "differ in generation 0; all randomness must come from the generator"),
        (ReadsUnevaluatedMeans, "telling a candidate as unevaluated"),
        (AcceptsAnyLength, "accepted estimates of 7 candidates for the 6 asked"),
    ],
)
def test_each_defect_fails_with_one_message(broken, message):
    with pytest.raises(ContractError, match=message) as failure:
        check_searcher(broken, "mountain-car")
    assert "To see it:\n    " in str(failure.value)
