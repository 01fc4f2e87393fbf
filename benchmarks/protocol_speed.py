"""CPU seconds of one run of the paper's protocol for each of the nine methods, beside
two baselines measured in the same script.

A run as in Whiteson and Stone 2006 (section 5): NEAT, population 100, 100 generations
of 10,000 episodes, the final champion over 1,000 further episodes. For each domain and
each of the nine methods of docs/paper-report (the paper's four allocators, interval
estimation with its own and its pooled deviation, MOSS, Ada-UCB, the knowledge gradient
and Thompson sampling; ``--allocators kalman moderated-ie`` adds the Kalman knowledge
gradient and interval estimation with moderated deviations), the
script measures one run in a fresh process on one
thread, after numba's compilation is warmed, and prints its CPU time as a ratio to
interval estimation's (``ie-own``) in the same domain and to the ``np.argmax``
baseline: 10^6 calls of ``np.argmax`` over 100 floats (one per episode of a run), timed
in the same worker process. With ``--baseline COMMIT`` it also runs a pinned earlier
commit (e.g. 653c8a5, the code before issue 11, extracted with ``git archive``),
alternating the two so that both meet the same machine load. It prints per run:

- total: process CPU seconds of the run (measurement code excluded);
- kernel: the generation's episodes alone, replayed in compiled code on the same
  networks and starts (before: the per-episode kernel the Python loop called; now:
  :func:`evalloc.runtime.compiled.replay_episodes`, what the compiled loop runs);
- allocator: select and observe alone, replayed with the recorded returns (before: the
  Python allocator; now: :func:`evalloc.runtime.compiled.replay_allocation`);
- loop: the rest of the generations' time (calls, checks, dispatch; now: packing the
  networks and building their plans);
- reproduction: ``searcher.tell`` (speciation and reproduction);
- networks: ``searcher.ask`` and the genomes' compilation to networks;
- other: the champion's 1,000 episodes, drawing the starts, the loop's summaries;
- whether the two runs' records (returns, choices, champion returns) are identical.

It also prints the physical reference, a bare compiled scheduling episode
(``domain.episodes``) for a linear 16-16 network, and the projected wall time of
``evalloc reproduce --full`` (25 runs per domain and allocator) on two cores.

Usage::

    python benchmarks/protocol_speed.py                     # full length: about 30 min
    python benchmarks/protocol_speed.py --generations 10    # a tenth of every run
    python benchmarks/protocol_speed.py --domains scheduling --allocators softmax ie-own
    python benchmarks/protocol_speed.py --baseline 653c8a5  # and the code before issue 11
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

DOMAINS = ("mountain-car", "scheduling")
TAU = {"mountain-car": 50.0, "scheduling": 500.0}  # the paper's softmax temperatures
ALLOCATORS: dict[str, tuple[str, dict[str, Any]]] = {
    "uniform": ("uniform", {}),
    "egreedy": ("egreedy", {"epsilon": 0.25}),
    "softmax": ("softmax", {}),  # tau per domain
    "ie-pooled": ("ie", {"alpha": 20.0, "std_estimate": "pooled"}),
    "ie-own": ("ie", {"alpha": 20.0, "std_estimate": "own"}),
    "moss": ("moss", {}),
    "ada-ucb": ("ada-ucb", {}),
    "kg": ("kg", {}),
    "thompson": ("thompson", {}),
    "kalman": ("kalman", {}),
    "moderated-ie": ("moderated-ie", {}),
}
NINE = [
    m for m in ALLOCATORS if m not in ("kalman", "moderated-ie")
]  # the methods of docs/paper-report
REFERENCE = "ie-own"  # the method every other is compared with, per domain
ARGMAX_CALLS = 10**6  # one per episode of a paper-length run
PARTS = ("kernel", "allocator", "loop", "reproduction", "networks", "other")
RUNS_PER_METHOD = 25  # evalloc reproduce --full
PAPER_ALLOCATORS = ("uniform", "egreedy", "softmax", "ie-own")  # the full protocol's four
ROOT = Path(__file__).resolve().parent.parent


# -- the measurement, in a worker process with either code on its path ---------------------


class _TimedSearcher:
    """The searcher with its ask, policy and tell timed."""

    def __init__(self, searcher: Any, clock: dict[str, float]) -> None:
        self._searcher = searcher
        self._clock = clock

    def __getattr__(self, name: str) -> Any:
        return getattr(self._searcher, name)

    def _timed(self, part: str, method: str, *args: Any) -> Any:
        began = time.process_time()
        try:
            return getattr(self._searcher, method)(*args)
        finally:
            self._clock[part] += time.process_time() - began

    def ask(self) -> Any:
        return self._timed("networks", "ask")

    def policy(self, candidate: Any) -> Any:
        return self._timed("networks", "policy", candidate)

    def tell(self, estimates: Any) -> None:
        self._timed("reproduction", "tell", estimates)


def _old_kernel_replayer(domain_name: str) -> Any:
    """Before: the per-episode kernel ``domain.episode`` called, replayed in compiled code."""
    import numba

    if domain_name == "scheduling":
        from evalloc.domains.job_scheduling import _episode_kernel as scheduling_kernel

        @numba.njit
        def replay_scheduling(nets, starts, masked, choices, out):
            for j in range(starts.shape[0]):
                n = nets[choices[j]]
                start = starts[j]
                net = (n[0], n[1], n[2], n[3], n[4], n[5], n[6])
                out[j] = scheduling_kernel(*net, start, masked)[0]

        return replay_scheduling
    from evalloc.domains.mountain_car import _episode_kernel as car_kernel

    @numba.njit
    def replay_car(nets, starts, masked, choices, out):
        for j in range(starts.shape[0]):
            n = nets[choices[j]]
            out[j] = car_kernel(n[0], n[1], n[2], n[3], n[4], n[5], n[6], starts[j])[0]

    return replay_car


def measure(spec: dict[str, Any]) -> dict[str, Any]:
    """One instrumented run with the evalloc on ``sys.path``; the figures as a dict."""
    from numba.typed import List

    from evalloc.allocators import make_allocator
    from evalloc.experiments.config import RunConfig
    from evalloc.experiments.execute import build_parts, single_threaded

    try:
        from evalloc.runtime import compiled as compiled_loop
        from evalloc.runtime import loop as loop_module
        from evalloc.runtime import run_online
    except ImportError:  # the code before issue 11: the Python loop takes a hook
        from evalloc.loop import run_generation_sequentially, run_online

        compiled_loop = None

    domain_name, name, params = spec["domain"], spec["allocator"], dict(spec["params"])
    generations, episodes = spec["generations"], spec["episodes"]
    replay_old = None if compiled_loop else _old_kernel_replayer(domain_name)

    def build(n_generations: int, n_episodes: int, champion: int) -> tuple[Any, ...]:
        config = RunConfig(
            domain=domain_name,
            searcher="neat",
            allocator=name,
            seed=spec["seed"],
            population=spec["population"],
            generations=n_generations,
            episodes_per_generation=n_episodes,
            champion_episodes=champion,
            allocator_params=params,
        )
        domain, searcher, allocator, *_, loop_seed = build_parts(config)  # (old: no prior)
        return domain, searcher, allocator, loop_seed

    clock = dict.fromkeys(("generations", *PARTS, "replays", "instrumented"), 0.0)

    def instrumented(domain: Any, policies: list, allocator: Any, starts, rng, generation):
        before = np.random.default_rng()
        before.bit_generator.state = rng.bit_generator.state
        began = time.process_time()
        if compiled_loop:
            returns, choices = compiled(domain)(policies, allocator, starts, rng)
        else:
            returns, choices = run_generation_sequentially(
                domain, policies, allocator, starts, rng, generation
            )
        clock["generations"] += time.process_time() - began
        clock["instrumented"] += 1
        began = time.process_time()
        replayed, kernel_seconds, allocator_seconds = _replay(
            domain, policies, starts, choices, returns, before, allocator
        )
        clock["kernel"] += kernel_seconds
        clock["allocator"] += allocator_seconds
        clock["replays"] += time.process_time() - began
        if not replayed:
            raise RuntimeError("a replay did not give back the run's returns and choices")
        return returns, choices

    def _replay(domain, policies, starts, choices, returns, rng, allocator):
        fresh = make_allocator(name, **params)
        fresh.start(len(policies), len(starts))
        if compiled_loop and not compiled_loop.GenerationRunner(domain).supports(
            policies, fresh, len(starts)
        ):  # an allocator without a compiled rule: its Python select and observe
            began = time.process_time()
            picks = np.empty(len(starts), dtype=np.int32)
            for j in range(len(starts)):
                picks[j] = i = fresh.select(rng)
                fresh.observe(i, float(returns[j]))
            allocator_seconds = time.process_time() - began
            began = time.process_time()
            again = compiled_loop.replay_episodes(domain, policies, starts, choices)
            kernel_seconds = time.process_time() - began
        elif compiled_loop:
            from evalloc.allocators import compiled_rule  # (the loop's rules since issue 19)

            lanes = type(fresh.compiled_record()) in compiled_rule.IGNORES_RETURNS
            two = domain_name == "mountain-car" and lanes
            began = time.process_time()
            again = compiled_loop.replay_episodes(domain, policies, starts, choices, two)
            kernel_seconds = time.process_time() - began
            began = time.process_time()
            picks = compiled_loop.replay_allocation(fresh, returns, rng)
            allocator_seconds = time.process_time() - began
        else:
            nets = List()
            for policy in policies:
                nets.append(policy.arrays())
            again = np.empty(len(starts))
            masked = getattr(domain, "masked", True)
            began = time.process_time()
            replay_old(nets, starts, masked, choices.astype(np.int64), again)
            kernel_seconds = time.process_time() - began
            picks = np.empty(len(starts), dtype=np.int32)
            began = time.process_time()
            for j in range(len(starts)):
                i = fresh.select(rng)
                fresh.observe(i, returns[j])
                picks[j] = i
            allocator_seconds = time.process_time() - began
        ok = np.array_equal(again, returns) and np.array_equal(picks, choices)
        return ok, kernel_seconds, allocator_seconds

    if compiled_loop:
        # run_online runs each generation through runtime.loop's GenerationRunner: time
        # it there (the compiled path's own class does the work).
        compiled = compiled_loop.GenerationRunner

        class Instrumented(compiled):
            def supports(self, policies, allocator, n_episodes):
                return True  # every generation comes here; the real class decides

            def __call__(self, policies, allocator, starts, rng, where="the generation"):
                return instrumented(self.domain, policies, allocator, starts, rng, where)

        loop_module.GenerationRunner = Instrumented

    def hook(domain: Any) -> dict[str, Any]:
        return {} if compiled_loop else {"run_generation": partial(instrumented, domain)}

    with single_threaded():
        # Warm-up: numba compiles (or loads) every kernel this run will use.
        domain, searcher, allocator, seed = build(2, max(300, spec["population"]), 10)
        run_online(searcher, allocator, domain, 2, max(300, spec["population"]), seed=seed,
                   champion_episodes=10, **hook(domain))  # fmt: skip
        clock = dict.fromkeys(clock, 0.0)
        domain, searcher, allocator, seed = build(generations, episodes, spec["champion"])
        timed = _TimedSearcher(searcher, clock)
        began = time.process_time()
        record = run_online(
            timed,
            allocator,
            domain,
            generations,
            episodes,
            seed=seed,
            champion_episodes=spec["champion"],
            **hook(domain),
        )
        elapsed = time.process_time() - began
    if clock["instrumented"] != generations:
        raise RuntimeError("some generations did not take the measured path")
    total = elapsed - clock["replays"]
    figures = {
        "total": total,
        "kernel": clock["kernel"],
        "allocator": clock["allocator"],
        "loop": clock["generations"] - clock["kernel"] - clock["allocator"],
        "reproduction": clock["reproduction"],
        "networks": clock["networks"],
    }
    figures["other"] = total - clock["generations"] - clock["reproduction"] - clock["networks"]
    digest = hashlib.sha256()
    for array in (record.returns, record.choices, record.champion_returns):
        digest.update(np.ascontiguousarray(array).tobytes())
    figures["online_mean"] = record.online_mean_return
    figures["champion_mean"] = record.champion_mean_return
    figures["digest"] = digest.hexdigest()
    figures["argmax"] = argmax_seconds()
    return figures


def argmax_seconds() -> float:
    """CPU seconds of 10^6 ``np.argmax`` calls over 100 floats: the cost of the least a
    Python-level decision per episode can take, the runs' yardstick."""
    x = np.random.default_rng(0).normal(size=100)
    argmax = np.argmax
    began = time.process_time()
    for _ in range(ARGMAX_CALLS):
        argmax(x)
    return time.process_time() - began


def bare_episode(spec: dict[str, Any]) -> dict[str, float]:
    """Microseconds per bare compiled scheduling episode, linear 16-16 networks."""
    from evalloc.domains import get_domain
    from evalloc.networks import SIGMOID, Network, linear_network

    domain = get_domain("scheduling")
    rng = np.random.default_rng(0)
    identity = linear_network(rng.uniform(-1, 1, 16 * 17), 16, 16)
    sigmoid = Network(
        16, *identity.arrays()[:5], np.where(np.arange(32) < 16, 0, SIGMOID), identity.outputs
    )
    starts = domain.draw_starts(rng, spec["episodes"])
    out = {}
    networks = {
        "linear 16-16, identity outputs": identity,
        "linear 16-16, sigmoid outputs (NEAT's first genomes)": sigmoid,
    }
    for label, net in networks.items():
        domain.episodes(net, starts[:10])
        best = np.inf
        for _ in range(5):
            began = time.process_time()
            domain.episodes(net, starts)
            best = min(best, time.process_time() - began)
        out[label] = best / len(starts) * 1e6
    return out


# -- the driver ------------------------------------------------------------------------


def _extract(commit: str, into: Path) -> Path:
    """The tree of ``commit`` (git archive), to run the code as it was."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", commit], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def _in_worker(code: Path, task: str, spec: dict[str, Any]) -> Any:
    env = {**os.environ, "PYTHONPATH": str(code), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", task, json.dumps(spec)],
        env=env,
        cwd=str(code),
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise RuntimeError(f"the {task} worker failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=10_000, help="per generation")
    parser.add_argument("--champion", type=int, default=1000)
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=DOMAINS)
    parser.add_argument("--allocators", nargs="+", default=NINE, choices=list(ALLOCATORS))
    parser.add_argument("--baseline", default=None, help="a git commit to compare with")
    parser.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        task, spec = args.worker[0], json.loads(args.worker[1])
        result = measure(spec) if task == "run" else bare_episode(spec)
        print(json.dumps(result))
        return

    print(f"load average at the start: {_load()}")
    results: dict[tuple[str, str, str], dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        codes = {"now": ROOT}
        if args.baseline:
            codes[f"before ({args.baseline})"] = _extract(args.baseline, Path(tmp))
        for label, code in codes.items():
            bare = _in_worker(code, "bare", {"episodes": 2000})
            for network, us in bare.items():
                print(f"bare scheduling episode, {network}, {label}: {us:.1f} us")
        for domain in args.domains:
            for short in args.allocators:
                name, params = ALLOCATORS[short]
                params = {**params, **({"tau": TAU[domain]} if name == "softmax" else {})}
                spec = {
                    "domain": domain,
                    "allocator": name,
                    "params": params,
                    "generations": args.generations,
                    "episodes": args.episodes,
                    "champion": args.champion,
                    "population": args.population,
                    "seed": args.seed,
                }
                for label, code in codes.items():
                    results[domain, short, label] = _in_worker(code, "run", spec)
                _print_runs(domain, short, results, list(codes))
    _print_ratios(args, results)
    _print_projection(args, results, list(codes))
    print(f"load average at the end: {_load()}")


def _print_runs(domain: str, short: str, results: dict, labels: list[str]) -> None:
    rows = [results[domain, short, label] for label in labels]
    print(f"\n{domain}, {short}:", end="")
    if len(rows) == 2:
        same = "identical records" if rows[0]["digest"] == rows[1]["digest"] else "records DIFFER"
        print(f" {rows[1]['total'] / rows[0]['total']:.1f}x faster than before, {same}", end="")
    print(f"\n  {'':>14} " + " ".join(f"{p:>12}" for p in ("total", *PARTS)))
    for label, row in zip(labels, rows, strict=True):
        cells = " ".join(f"{row[p]:12.2f}" for p in ("total", *PARTS))
        print(
            f"  {label:>14} {cells}   (CPU s; on-line mean {row['online_mean']:.2f}, "
            f"champion {row['champion_mean']:.2f})"
        )


def _print_ratios(args: argparse.Namespace, results: dict) -> None:
    """Every run's CPU time over ie-own's in its domain and over the argmax baseline
    (scaled to a paper-length run's 10^6 episodes)."""
    print(f"\nratios, now (runs of {args.generations} x {args.episodes} episodes):")
    print(f"  {'':>24} {'s CPU':>9} {'/ ' + REFERENCE:>10} {'/ argmax':>9}")
    for domain in args.domains:
        reference = results.get((domain, REFERENCE, "now"))
        for short in args.allocators:
            row = results[domain, short, "now"]
            episodes = args.generations * args.episodes
            argmax = row["argmax"] * episodes / ARGMAX_CALLS
            versus = f"{row['total'] / reference['total']:10.2f}" if reference else " " * 10
            print(
                f"  {domain + ', ' + short:>24} {row['total']:9.2f} {versus} "
                f"{row['total'] / argmax:9.2f}"
            )


def _print_projection(args: argparse.Namespace, results: dict, labels: list[str]) -> None:
    """25 runs per domain and paper allocator, spread over two cores."""
    methods = [(d, a) for d in args.domains for a in PAPER_ALLOCATORS if a in args.allocators]
    if not methods:
        return
    scale = 100 / args.generations  # a shortened run, scaled to the paper's length
    note = "" if scale == 1 else f" (runs of {args.generations} generations, x {scale:g}: rough)"
    print(
        f"\nprojected `evalloc reproduce --full` ({RUNS_PER_METHOD} runs x {len(methods)} "
        f"methods) on two cores{note}:"
    )
    for label in labels:
        cpu = sum(results[d, a, label]["total"] for d, a in methods) * RUNS_PER_METHOD * scale
        print(f"  {label:>14}: {cpu:8.0f} CPU s, {cpu / 2 / 60:6.1f} min wall")


if __name__ == "__main__":
    main()
