"""The scheduling kernel beside a plain incremental reference written from the domain's
specification, in the same process: how far the kernel is from the incremental limit.

The reference (:func:`incremental_episode`) is what a direct implementation of server
job scheduling with a linear 16-16 policy costs at the least: one first-in first-out
queue per (type, age range) pair (a job's age order is its arrival order, so the pair's
oldest job is its front, and a job that turns 50, 100 or 150 moves from the front of one
pair to the back of the next), and the outputs ``z = b + W x`` updated only in the
columns whose inputs changed (``z += W[:, i] * dx_i``, a few columns per step), then the
first argmax of ``z`` over the non-empty pairs. It rounds differently from the kernel
(which forms every output's sum as the network's forward pass does, bit for bit), so the
script counts the episodes whose returns are identical.

Printed: microseconds per episode of the kernel (``ServerJobScheduling.episodes``) and
of the reference, their ratio (kernel / reference: 1.0 is the incremental limit), the
best of ``--repeats`` alternating timings in CPU time (``time.process_time``) in a fresh
worker process, for a linear 16-16 network with identity outputs (CMA-ES's policies, the
reference's case), and the kernel alone for the same network with NEAT's sigmoid outputs
and for a NEAT-like network with hidden nodes; and the machine's load average. With
``--baseline COMMIT`` the same worker also runs the code of an earlier commit (extracted
with ``git archive``), ``--rounds`` times alternating with the current code, so that the
two kernels' ratios to the same reference are measured in one run.

Run:  python benchmarks/scheduling_kernel.py [--episodes 10000] [--repeats 5]
      python benchmarks/scheduling_kernel.py --baseline cea40f4 --rounds 3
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

import numba
import numpy as np

from evalloc.domains import get_domain
from evalloc.domains.job_scheduling import (
    EPISODE_STEPS,
    N_ARRIVALS,
    N_INITIAL,
    N_PAIRS,
    N_RANGES,
    RANGE_WIDTH,
    UTILITY_TABLE,
)
from evalloc.networks import SIGMOID, Network, linear_network

INPUTS = np.arange(EPISODE_STEPS + 1) / 25.0  # the network input of each count


@numba.njit(cache=False)
def incremental_episode(types: np.ndarray, w: np.ndarray, b: np.ndarray) -> float:
    """The return of one masked episode of the linear policy ``z = b + w x`` (identity
    outputs; ``w`` (16, 16) output by input) on the 200 job types ``types``."""
    fifo = np.empty((N_PAIRS, EPISODE_STEPS), dtype=np.int64)  # job numbers per pair
    head = np.zeros(N_PAIRS, dtype=np.int64)
    tail = np.zeros(N_PAIRS, dtype=np.int64)
    counts = np.zeros(N_PAIRS, dtype=np.int64)
    seen = np.zeros(N_PAIRS, dtype=np.int64)  # the counts z was last updated for
    z = b.copy()
    for q in range(N_INITIAL):
        pair = N_RANGES * types[q]
        fifo[pair, tail[pair]] = q
        tail[pair] += 1
        counts[pair] += 1
    total = 0.0
    for step in range(EPISODE_STEPS):
        for i in range(N_PAIRS):  # z = b + W x, only the columns whose input changed
            if counts[i] != seen[i]:
                dx = INPUTS[counts[i]] - INPUTS[seen[i]]
                for o in range(N_PAIRS):
                    z[o] += w[o, i] * dx
                seen[i] = counts[i]
        action = -1
        for i in range(N_PAIRS):  # the first argmax over the non-empty pairs
            if counts[i] > 0 and (action < 0 or z[i] > z[action]):
                action = i
        q = fifo[action, head[action]]  # the pair's oldest job
        head[action] += 1
        counts[action] -= 1
        age = step if q < N_INITIAL else step - (q - N_INITIAL + 1)
        total += UTILITY_TABLE[types[q], age]
        for kind in range(4):  # jobs turning 50, 100 or 150 move on, oldest first
            for r in range(N_RANGES - 2, -1, -1):
                pair = N_RANGES * kind + r
                while head[pair] < tail[pair]:
                    j = fifo[pair, head[pair]]
                    born = 0 if j < N_INITIAL else j - N_INITIAL + 1
                    if step + 1 - born < RANGE_WIDTH * (r + 1):
                        break
                    head[pair] += 1
                    counts[pair] -= 1
                    fifo[pair + 1, tail[pair + 1]] = j
                    tail[pair + 1] += 1
                    counts[pair + 1] += 1
        if step < N_ARRIVALS:
            q = N_INITIAL + step
            pair = N_RANGES * types[q]
            fifo[pair, tail[pair]] = q
            tail[pair] += 1
            counts[pair] += 1
    return total


@numba.njit(cache=False)
def incremental_episodes(starts: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    returns = np.empty(starts.shape[0])
    for e in range(starts.shape[0]):
        returns[e] = incremental_episode(starts[e], w, b)
    return returns


def networks(rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Network]]:
    """The parameters of a linear 16-16 network and the networks timed."""
    params = rng.uniform(-1, 1, N_PAIRS * (N_PAIRS + 1))
    identity = linear_network(params, N_PAIRS, N_PAIRS)
    sigmoid = Network(
        N_PAIRS,
        *identity.arrays()[:5],
        np.where(np.arange(2 * N_PAIRS) < N_PAIRS, 0, SIGMOID),
        identity.outputs,
    )
    edges = [(i, N_PAIRS + o, float(rng.normal())) for i in range(N_PAIRS) for o in range(N_PAIRS)]
    for h in range(3):  # a NEAT genome after three add-node mutations: a link split
        node, target = 2 * N_PAIRS + h, N_PAIRS + int(rng.integers(N_PAIRS))
        edges += [(int(rng.integers(N_PAIRS)), node, 1.0), (node, target, float(rng.normal()))]
    bias = {N_PAIRS + o: float(rng.normal()) for o in range(N_PAIRS)}
    hidden = Network.from_edges(
        N_PAIRS, range(N_PAIRS, 2 * N_PAIRS), edges, bias=bias, activation=SIGMOID
    )
    nets = {
        "linear 16-16, identity outputs": identity,
        "linear 16-16, sigmoid outputs (NEAT's first genomes)": sigmoid,
        "NEAT-like, 3 hidden nodes, sigmoid outputs": hidden,
    }
    return params, nets


def measure(episodes: int, repeats: int) -> dict[str, float]:
    """In this process (a worker): microseconds per episode of each run, the best of
    ``repeats`` alternating timings, and how many returns kernel and reference share."""
    domain = get_domain("scheduling")
    rng = np.random.default_rng(0)
    params, nets = networks(rng)
    starts = domain.draw_starts(rng, episodes)
    # linear_network's parameters: W (16 x 16, row-major), then b.
    w = np.ascontiguousarray(params[: N_PAIRS * N_PAIRS].reshape(N_PAIRS, N_PAIRS))
    b = np.ascontiguousarray(params[N_PAIRS * N_PAIRS :])
    kernel = domain.episodes(nets[IDENTITY_NET], starts)[0]
    identical = float((incremental_episodes(starts, w, b) == kernel).sum())
    runs = {label: (lambda net=net: domain.episodes(net, starts)) for label, net in nets.items()}
    runs[REFERENCE] = lambda: incremental_episodes(starts, w, b)
    best = dict.fromkeys(runs, np.inf)
    for _ in range(repeats):  # alternate, so that every run meets the same load
        for label, run in runs.items():
            began = time.process_time()
            run()
            best[label] = min(best[label], time.process_time() - began)
    out = {label: seconds / episodes * 1e6 for label, seconds in best.items()}
    out["identical"] = identical
    return out


IDENTITY_NET = "linear 16-16, identity outputs"
REFERENCE = "incremental reference, linear 16-16, identity outputs"
ROOT = Path(__file__).resolve().parent.parent


def _in_worker(code: Path, episodes: int, repeats: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(code), "OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, str(Path(__file__).resolve()), "--worker", str(episodes), str(repeats)]
    done = subprocess.run(argv, env=env, cwd=str(code), capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"the worker failed:\n{done.stderr[-3000:]}")
    result: dict[str, float] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5, help="timings per worker")
    parser.add_argument("--rounds", type=int, default=1, help="workers per code, alternating")
    parser.add_argument("--baseline", default=None, help="a git commit to compare with")
    parser.add_argument("--worker", nargs=2, type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(measure(*args.worker)))
        return
    if min(args.episodes, args.repeats, args.rounds) < 1:
        parser.error("--episodes, --repeats and --rounds must be at least 1")
    print("load average at the start: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    with tempfile.TemporaryDirectory() as tmp:
        codes = {"now": ROOT}
        if args.baseline:
            archive = subprocess.run(
                ["git", "-C", str(ROOT), "archive", args.baseline], check=True, capture_output=True
            ).stdout
            subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
            codes[f"before ({args.baseline})"] = Path(tmp)
        best: dict[str, dict[str, float]] = {label: {} for label in codes}
        for _ in range(args.rounds):  # alternate the codes, so that both meet the same load
            for label, code in codes.items():
                result = _in_worker(code, args.episodes, args.repeats)
                for key, value in result.items():
                    best[label][key] = min(best[label].get(key, np.inf), value)
    for label, result in best.items():
        print(f"\n{label}:")
        print(
            f"  identical returns, kernel and reference: {int(result.pop('identical'))} "
            f"of {args.episodes} episodes"
        )
        for key, us in result.items():
            print(f"  {key}: {us:.2f} us per episode")
        print(
            f"  kernel / incremental reference, {IDENTITY_NET}: "
            f"{result[IDENTITY_NET] / result[REFERENCE]:.2f}x"
        )
    print("\nload average at the end: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
