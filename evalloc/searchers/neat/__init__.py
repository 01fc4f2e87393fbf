"""NEAT, NeuroEvolution of Augmenting Topologies (Stanley and Miikkulainen 2002).

The method the paper evolves its policies with (Whiteson and Stone 2006, section 2,
settings in Appendix A), as an ask/tell :class:`~evalloc.searchers.base.Searcher`:

- :mod:`.config` -- :class:`NEATConfig`, every setting, with the paper's presets;
- :mod:`.genome` -- genes, mutations (weights, add-node, add-link), crossover,
  compilation to a :class:`~evalloc.networks.Network`;
- :mod:`.innovation` -- innovation numbers shared within a generation;
- :mod:`.distance` -- the compatibility distance, Eq. (1);
- :mod:`.species` -- speciation with a threshold adapting to the target species count;
- :mod:`.reproduction` -- fitness sharing, offspring per species, elitism, mating;
- :mod:`.searcher` -- :class:`NEAT`, the generation cycle.

Why not neat-python? neat-python 2.0.0 (the usual Python choice) keeps a fixed
compatibility threshold (no adaptive target number of species), has no interspecies
mating, and draws from Python's global ``random`` state, which an ask/tell searcher
driven by an explicit ``numpy.random.Generator`` cannot control; it also owns the
loop (``Population.run``) rather than offering ask/tell. The paper's NEAT needs the
first two, and the project's reproducibility the third, so this NEAT is the project's
own. ``benchmarks/neat_generation.py`` compares the two on a mountain-car generation.

Example::

    import numpy as np
    from evalloc.searchers.neat import NEAT, NEATConfig

    neat = NEAT(20, 3, rng=np.random.default_rng(0), config=NEATConfig.mountain_car())
    networks = [neat.policy(g) for g in neat.ask()]
"""

from evalloc.searchers.neat.config import NEATConfig
from evalloc.searchers.neat.genome import Genome
from evalloc.searchers.neat.searcher import NEAT

__all__ = ["NEAT", "Genome", "NEATConfig"]
