"""Whether the current code gives the paper report's records, and what the grid would cost.

Re-runs a sample of the runs of ``docs/paper-report/runs.csv`` (the 450-run grid of
``docs/paper-report/protocol.json``: nine methods, two domains, 25 seeds) with the
current code, one at a time in this process on one thread, and compares each run's
on-line mean return and champion mean return with the recorded ones (exactly: the CSV
holds ``repr`` of the floats). From the measured CPU seconds per run it extrapolates
the whole grid's time on two cores (each method's mean run time x its 25 runs, halved):
an extrapolation, not a measurement of the grid.

Usage::

    python benchmarks/protocol_records.py                   # one run per method and domain
    python benchmarks/protocol_records.py --per-method 2 --domains scheduling
    python benchmarks/protocol_records.py --generations 2   # shortened: timing only
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = ROOT / "docs" / "paper-report" / "runs.csv"


def main(argv: list[str] | None = None) -> None:
    from evalloc.experiments.config import RunConfig
    from evalloc.experiments.execute import execute_run

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--per-method", type=int, default=1, help="runs per method and domain")
    parser.add_argument("--domains", nargs="+", default=["mountain-car", "scheduling"])
    parser.add_argument("--methods", nargs="+", help="method labels of runs.csv (default all)")
    parser.add_argument("--generations", type=int, help="shorten every run (no comparison)")
    args = parser.parse_args(argv)
    with open(RUNS, encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    chosen: dict[tuple[str, str], list[dict[str, str]]] = defaultdict(list)
    for row in rows:
        key = (row["domain"], row["method"])
        if row["domain"] in args.domains and (not args.methods or row["method"] in args.methods):
            if len(chosen[key]) < args.per_method:
                chosen[key].append(row)
    runs_per_method: dict[tuple[str, str], int] = defaultdict(int)
    for row in rows:
        runs_per_method[row["domain"], row["method"]] += 1
    print(f"load average at the start: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    seconds: dict[tuple[str, str], list[float]] = defaultdict(list)
    identical = differ = 0
    for (domain, method), picked in chosen.items():
        for row in picked:
            generations = args.generations or int(row["generations"])
            config = RunConfig(
                domain=domain,
                searcher=row["searcher"],
                allocator=row["allocator"],
                seed=int(row["seed"]),
                population=int(row["population"]),
                generations=generations,
                episodes_per_generation=int(row["episodes_per_generation"]),
                champion_episodes=int(row["champion_episodes"]),
                searcher_params=json.loads(row["searcher_params"]),
                allocator_params=json.loads(row["allocator_params"]),
                episode_workers=int(row["episode_workers"]),
            )
            began = time.process_time()
            result = execute_run(config)
            cpu = time.process_time() - began
            seconds[domain, method].append(cpu)
            online, champion = result.online_mean_return, result.champion_mean_return
            if args.generations:
                verdict = "shortened: not compared"
            elif online == float(row["online_mean_return"]) and champion == float(
                row["champion_mean_return"]
            ):
                verdict, identical = "identical", identical + 1
            else:
                verdict, differ = (
                    f"DIFFERS (recorded {row['online_mean_return']}, "
                    f"{row['champion_mean_return']})",
                    differ + 1,
                )
            print(
                f"{domain:>12} {method:>20} seed {row['seed']:>2}: on-line {online!r}, "
                f"champion {champion!r}, {cpu:7.1f} s CPU (recorded {row['wall_seconds']} s "
                f"wall): {verdict}",
                flush=True,
            )
    if not args.generations:
        print(f"\n{identical} runs identical to runs.csv, {differ} differ")
    scale = 1.0 if not args.generations else 100 / args.generations
    total = sum(sum(s) / len(s) * scale * runs_per_method[key] for key, s in seconds.items())
    covered = sum(runs_per_method[key] for key in seconds)
    note = "" if scale == 1.0 else f", runs of {args.generations} generations x {scale:g}"
    print(
        f"extrapolated: the {covered} runs of these methods in runs.csv, {total:.0f} CPU s, "
        f"{total / 2 / 60:.1f} min on two cores (from {sum(map(len, seconds.values()))} "
        f"measured runs{note}; an extrapolation, not a timing of the grid)"
    )
    print(f"load average at the end: {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
