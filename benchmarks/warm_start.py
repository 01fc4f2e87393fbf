"""Whether the first run after ``evalloc warm-up`` compiles anything.

Runs ``evalloc warm-up`` in a process of its own, with numba's on-disk cache in a fresh
folder (``NUMBA_CACHE_DIR``), then, in a new process on the same cache, one short NEAT
run per domain and method (the first run of a session), and counts, over every numba
function of evalloc, the signatures numba had to compile because the cache did not
hold them (``dispatcher.stats.cache_misses``). The same run is then repeated in that
process: the CPU time of the first run beyond the second's is what the first run paid
for loading (or compiling) its kernels.

Usage::

    python benchmarks/warm_start.py                      # fresh cache: several minutes
    python benchmarks/warm_start.py --reuse-cache        # numba's usual cache folder
    python benchmarks/warm_start.py --domains scheduling --allocators ie thompson
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DOMAINS = ("mountain-car", "scheduling")
METHODS = ("uniform", "egreedy", "softmax", "ie", "moss", "ada-ucb", "kg", "thompson", "kalman")
TAU = {"mountain-car": 50.0, "scheduling": 500.0}


def first_runs(domains: list[str], allocators: list[str]) -> dict[str, Any]:
    """In this process: a short run per domain and method, twice; the compilations the
    first runs needed and the CPU seconds of both."""
    import numba
    import numpy as np

    from evalloc.allocators import make_allocator
    from evalloc.domains import get_domain
    from evalloc.runtime import run_online
    from evalloc.searchers import make_searcher

    def one(domain_name: str, name: str) -> None:
        domain = get_domain(domain_name)
        neat = make_searcher("neat", domain, population=20, rng=np.random.default_rng(0))
        alloc = make_allocator(name, **({"tau": TAU[domain_name]} if name == "softmax" else {}))
        run_online(neat, alloc, domain, 2, 200, seed=0, champion_episodes=10)

    began = time.process_time()
    for d in domains:
        for a in allocators:
            one(d, a)
    first = time.process_time() - began
    misses = {}
    for module_name, module in list(sys.modules.items()):
        if not module_name.startswith("evalloc"):
            continue
        for attribute, value in vars(module).items():
            if isinstance(value, numba.core.dispatcher.Dispatcher):
                n = sum(value.stats.cache_misses.values())
                if n:
                    misses[f"{module_name}.{attribute}"] = n
    began = time.process_time()
    for d in domains:
        for a in allocators:
            one(d, a)
    second = time.process_time() - began
    return {"first": first, "second": second, "compiled": misses}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=DOMAINS)
    parser.add_argument("--allocators", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--reuse-cache", action="store_true", help="numba's usual cache")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        spec = json.loads(args.worker)
        print(json.dumps(first_runs(spec["domains"], spec["allocators"])))
        return
    print(f"load average at the start: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        if not args.reuse_cache:
            env["NUMBA_CACHE_DIR"] = cache
        began = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "evalloc.cli", "warm-up"],
            env=env,
            check=True,
            capture_output=True,
        )
        print(f"evalloc warm-up: {time.perf_counter() - began:.1f} s wall")
        spec = json.dumps({"domains": args.domains, "allocators": args.allocators})
        done = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "--worker", spec],
            env=env,
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            raise SystemExit(f"the run worker failed:\n{done.stderr[-3000:]}")
        result = json.loads(done.stdout.strip().splitlines()[-1])
    runs = len(args.domains) * len(args.allocators)
    print(
        f"{runs} short runs (NEAT, 20 candidates, 2 generations of 200 episodes) in a new process:"
    )
    print(f"  first time:  {result['first']:.2f} s CPU")
    print(f"  second time: {result['second']:.2f} s CPU (same process, everything loaded)")
    compiled = result["compiled"]
    print(f"  numba functions the first runs compiled: {len(compiled)}")
    for name, n in sorted(compiled.items()):
        print(f"    {name}: {n} signature(s)")
    print(f"load average at the end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
