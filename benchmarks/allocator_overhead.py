"""Cost of one ``select`` + ``observe`` per episode, for every registered allocator.

The on-line loop calls the allocator once per episode, a million times per run of the
paper's protocol, so this is per-episode overhead on top of the episode itself. Setup:
K = 100 candidates, e = 10,000 episodes per generation (the paper's sizes), returns
``mean_i + noise_t`` from precomputed Python floats so that drawing them costs almost
nothing. Baselines, measured in the same run with the same loop:

- "loop + 2 no-op method calls": the loop itself and two empty method calls, the
  floor of any allocator called through this interface;
- "np.argmax over 100 floats": one ``np.argmax`` call per episode;
- "rng.random()": one scalar draw from a numpy Generator per episode.

Target: at most 5 microseconds per episode for every allocator.

Run:  python benchmarks/allocator_overhead.py [--generations 100]
"""

import argparse
import os
import time

import numpy as np

from evalloc.allocators import ALLOCATORS, make_allocator

K, E = 100, 10_000
TARGET_US = 5.0
PARAMS = {"softmax": {"tau": 20.0}}  # tau on the scale of the returns below


class NoOp:
    """Same interface, no work: the floor of the loop."""

    def start(self, n, budget):
        pass

    def select(self, rng):
        return 7

    def observe(self, i, x):
        pass


def time_allocator(alloc, means, noise, rng, generations):
    """Per-episode microseconds of select + observe, one value per generation."""
    per_generation = []
    for _ in range(generations):
        alloc.start(K, E)
        select, observe = alloc.select, alloc.observe
        t0 = time.perf_counter()
        for t in range(E):
            i = select(rng)
            observe(i, means[i] + noise[t])
        per_generation.append((time.perf_counter() - t0) / E * 1e6)
    return np.array(per_generation)


def time_call(fn, generations):
    """Per-call microseconds of ``fn()`` in the same kind of loop, per generation."""
    per_generation = []
    for _ in range(generations):
        t0 = time.perf_counter()
        for _ in range(E):
            fn()
        per_generation.append((time.perf_counter() - t0) / E * 1e6)
    return np.array(per_generation)


def main():
    parser = argparse.ArgumentParser(description="allocator select + observe overhead")
    parser.add_argument("--generations", type=int, default=100)
    args = parser.parse_args()
    g = args.generations
    data = np.random.default_rng(0)
    means = data.normal(-500.0, 100.0, K).tolist()
    noise = (data.standard_normal(E) * 100.0).tolist()
    rng = np.random.default_rng(1)
    floats = data.random(K)

    baselines = [
        ("loop + 2 no-op method calls", time_allocator(NoOp(), means, noise, rng, g)),
        ("np.argmax over 100 floats", time_call(lambda: np.argmax(floats), g)),
        ("rng.random()", time_call(rng.random, g)),
    ]
    loop = float(np.median(baselines[0][1]))
    print(f"K = {K}, e = {E:,}, {g} generations; microseconds per episode over generations")
    # The machine may be shared: the load says how much the numbers are inflated, and
    # the best generation is the closest to the uncontended cost.
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    header = f"{'':<56} {'median':>7} {'best':>6}"
    print(f"{'baseline':<56} {'median':>7} {'best':>6}")
    for name, us in baselines:
        print(f"{name:<56} {np.median(us):>7.2f} {us.min():>6.2f}")
    print(f"\n{'allocator':<56}{header[56:]} {'- loop':>7}  target <= {TARGET_US:g} us (median)")
    for name in ALLOCATORS:
        try:
            alloc = make_allocator(name, **PARAMS.get(name, {}))
        except ValueError as err:  # a registered allocator that needs parameters
            print(f"{name:<56} skipped: {err}")
            continue
        time_allocator(alloc, means, noise, rng, 1)  # compile the numba kernels first
        us = time_allocator(alloc, means, noise, rng, g)
        med = float(np.median(us))
        verdict = "ok" if med <= TARGET_US else "OVER"
        print(f"{alloc!r:<56} {med:>7.2f} {us.min():>6.2f} {med - loop:>7.2f}  {verdict}")


if __name__ == "__main__":
    main()
