"""evalloc: on-line evaluation allocation for noisy policy search.

When an agent learns on-line every evaluation episode is real and its reward counts.
An *evaluation allocator* decides, before every episode, which candidate policy of the
current generation runs next (Whiteson and Stone, "On-line evolutionary computation for
reinforcement learning in stochastic domains", GECCO 2006), and hands per-candidate
fitness estimates back to the policy-search method.
"""

__version__ = "0.1.0"

from evalloc import domains  # noqa: F401  (registers the gymnasium ids on import)
