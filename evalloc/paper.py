"""Every number and setting taken from the paper, in one place.

Whiteson and Stone, "On-line evolutionary computation for reinforcement learning in
stochastic domains", GECCO 2006. The command line, the grid presets, NEAT's presets and
the report read from here; nothing else in evalloc restates these values. This module
imports nothing of evalloc, so every floor may read it.

Section and figure numbers are the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

CITATION = (
    "Whiteson and Stone, On-line evolutionary computation for reinforcement learning in "
    "stochastic domains, GECCO 2006"
)

# ----------------------------------------------------------------- the protocol (Sec. 5)

DOMAINS = ("mountain-car", "scheduling")
ALLOCATORS = ("uniform", "egreedy", "softmax", "ie")  # off-line NEAT, then Sec. 3.1-3.3
SEARCHER = "neat"

POPULATION = 100  # |P|
EPISODES_PER_GENERATION = 10_000  # e: 100 episodes per candidate under uniform allocation
GENERATIONS = 100  # 1,000,000 episodes per run
RUNS = 25  # independent runs per method
CHAMPION_EPISODES = 1000  # the final champion's off-line evaluation
MOVING_AVERAGE_WINDOW = 1000  # Figure 4: a uniform moving average over 1,000 episodes
SIGNIFICANCE_LEVEL = 0.05  # "Student's t-tests confirm, with 95% confidence"

#: The protocol's sizes, under the names the runner uses.
SIZES: dict[str, int] = {
    "population": POPULATION,
    "generations": GENERATIONS,
    "episodes_per_generation": EPISODES_PER_GENERATION,
    "champion_episodes": CHAMPION_EPISODES,
}

# ------------------------------------------------- evalloc's reduced protocol (not the paper's)

#: The embedded default of ``evalloc reproduce``, chosen by measurement on a 2-core
#: machine: the paper's protocol with a fifth of the generations, a fifth of the
#: episodes per generation (20 per candidate instead of 100) and 5 runs per method, 40
#: runs of 40,000 episodes, about 150 core-seconds. Mountain car then shows all of the
#: paper's on-line orderings with significance.
REDUCED: dict[str, int] = {
    "runs": 5,
    "population": POPULATION,
    "generations": GENERATIONS // 5,
    "episodes_per_generation": EPISODES_PER_GENERATION // 5,
    "champion_episodes": CHAMPION_EPISODES,
}

#: The paper's protocol under the same keys as :data:`REDUCED` (``evalloc reproduce --full``).
FULL: dict[str, int] = {"runs": RUNS, **SIZES}

# ---------------------------------------------------------- settings per domain (Sec. 5)

#: ``{component: {domain: parameters}}``: the allocators' settings (Sec. 5: epsilon 0.25;
#: tau 50 in mountain car and 500 in scheduling; alpha 20, 80% intervals) and NEAT's
#: weight mutation power (Appendix A: 0.005 in mountain car, 0.5 in scheduling).
SETTINGS: dict[str, dict[str, dict[str, Any]]] = {
    "egreedy": {"mountain-car": {"epsilon": 0.25}, "scheduling": {"epsilon": 0.25}},
    "softmax": {"mountain-car": {"tau": 50.0}, "scheduling": {"tau": 500.0}},
    "ie": {"mountain-car": {"alpha": 20.0}, "scheduling": {"alpha": 20.0}},
    "neat": {
        "mountain-car": {"weight_mutation_power": 0.005},
        "scheduling": {"weight_mutation_power": 0.5},
    },
}


def settings(component: str, domain: str) -> dict[str, Any]:
    """The paper's parameters for a searcher or allocator in a domain ({} if it gives none)."""
    return dict(SETTINGS.get(component, {}).get(domain, {}))


#: Components whose paper settings the component applies itself, from the domain's
#: name, so that a run configuration does not record them: NEAT
#: (:func:`evalloc.searchers.make_searcher` starts from :data:`SETTINGS` ``["neat"]``).
APPLIED_BY_THE_COMPONENT = ("neat",)


def recorded_settings(component: str, domain: str) -> dict[str, Any]:
    """The paper's parameters that a run configuration records for ``component`` in
    ``domain``, before the user's overrides: the allocators' (:data:`SETTINGS`), and
    nothing for NEAT, whose weight mutation power :func:`evalloc.searchers.make_searcher`
    applies (see :data:`APPLIED_BY_THE_COMPONENT`).

    ``evalloc run``, ``evalloc grid``, the grid presets and JSON grids all build their
    configurations from this, so one experiment has one identity (and one folder).
    NEAT's setting stays out of the identity because the paper's runs
    (``docs/paper-report/runs.csv``) were recorded so: recording it now would give
    those runs new identities for the same numbers.
    """
    if component in APPLIED_BY_THE_COMPONENT:
        return {}
    return settings(component, domain)


#: NEAT's parameters that the paper gives for both domains (Appendix A).
NEAT_APPENDIX_A: dict[str, Any] = {
    "excess_coefficient": 1.0,  # c1
    "disjoint_coefficient": 1.0,  # c2
    "weight_coefficient": 2.0,  # c3
    "survival_threshold": 0.2,
    "elitism_min_members": 5,  # "the champion of each species with more than five networks"
    "interspecies_mating_rate": 0.01,
    "target_species": 6,
    "dropoff_age": 100,
    "recurrent_link_prob": 0.0,
}

# -------------------------------------------------------------- reported results (Sec. 5)

#: The final champions' scores over 1,000 episodes ("approximately"); the paper gives
#: on-line rewards only as plots (Figures 4 and 5).
CHAMPION_SCORES: dict[str, dict[str, float]] = {
    "mountain-car": {"uniform": -52.0, "egreedy": -52.0, "softmax": -52.0, "ie": -52.0},
    "scheduling": {
        "uniform": -10_100.0,
        "egreedy": -11_100.0,
        "softmax": -10_100.0,
        "ie": -10_100.0,
    },
}


@dataclass(frozen=True)
class PaperClaim:
    """One claim of Section 5, as the report checks it.

    Attributes:
        key: a short name; :mod:`evalloc.experiments.report.claims` judges it under it.
        text: the claim, in the report's words.
        domains: the domains it is made for.
        methods: the allocators whose runs it needs.
    """

    key: str
    text: str
    domains: tuple[str, ...]
    methods: tuple[str, ...]


CLAIMS: tuple[PaperClaim, ...] = (
    PaperClaim(
        "online-above-uniform",
        "All three on-line methods (ε-greedy, softmax, interval estimation) accrue more "
        "reward per episode than uniform allocation (off-line NEAT) (Figs. 4, 5)",
        DOMAINS,
        ALLOCATORS,
    ),
    PaperClaim(
        "beat-egreedy",
        "Softmax and interval estimation accrue more reward than ε-greedy (Figs. 4, 5)",
        DOMAINS,
        ("egreedy", "softmax", "ie"),
    ),
    PaperClaim(
        "all-pairs-but-one",
        "Every pair of methods differs significantly on-line except softmax and "
        "interval estimation (t-tests, 95%)",
        DOMAINS,
        ALLOCATORS,
    ),
    PaperClaim(
        "softmax-ie-alike",
        "Softmax and interval estimation do not differ significantly on-line",
        DOMAINS,
        ("softmax", "ie"),
    ),
    PaperClaim(
        "ie-as-much",
        "Interval estimation earns at least as much reward overall as softmax (Fig. 5)",
        ("mountain-car",),
        ("softmax", "ie"),
    ),
    PaperClaim(
        "champions-near-paper",
        "The final champions of all four methods score about -52",
        ("mountain-car",),
        ALLOCATORS,
    ),
    PaperClaim(
        "champions-near-paper",
        "Champions score about -10,100 (off-line, softmax, interval estimation) and "
        "-11,100 (ε-greedy)",
        ("scheduling",),
        ALLOCATORS,
    ),
    PaperClaim(
        "egreedy-champion-worse",
        "ε-greedy's final champions are worse than those of the other methods",
        ("scheduling",),
        ALLOCATORS,
    ),
    PaperClaim(
        "no-offline-cost",
        "Softmax and interval estimation do not sacrifice champion quality: their "
        "champions are not significantly worse than uniform allocation's (off-line NEAT)",
        DOMAINS,
        ("uniform", "softmax", "ie"),
    ),
)


def claims_for(domain: str) -> list[PaperClaim]:
    """The claims of Section 5 made for ``domain``, in the paper's order."""
    return [c for c in CLAIMS if domain in c.domains]
