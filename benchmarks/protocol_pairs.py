"""One method against every other at the paper's protocol, seed by seed, from runs.csv.

Every method of docs/paper-report/runs.csv ran the same seeds (0-24), and a seed fixes
the episodes' start states, so two methods can be compared on the seeds both have:
the mean difference in on-line reward per episode with its 95% t-interval and a paired
t-test, beside each method's mean over those seeds. A method with fewer runs than the
others (a protocol still running) is compared on the seeds it has.

Run:  python benchmarks/protocol_pairs.py [--method moderated-ie]
          [--runs docs/paper-report/runs.csv] [--more RESULTS/report/runs.csv]
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats


def read(paths: list[Path]) -> dict[tuple[str, str], dict[int, float]]:
    """``{(domain, method): {seed: online mean return}}`` from runs.csv files."""
    out: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    for path in paths:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                key = (row["domain"], row["method"])
                out[key][int(row["seed"])] = float(row["online_mean_return"])
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--method", default="moderated-ie")
    p.add_argument("--runs", type=Path, default=Path("docs/paper-report/runs.csv"))
    p.add_argument("--more", type=Path, action="append", default=[],
                   help="further runs.csv files (e.g. a report of new runs)")  # fmt: skip
    a = p.parse_args()
    for path in [a.runs, *a.more]:
        if not path.is_file():
            p.error(f"{path} is not a file; give a report's runs.csv")
    runs = read([a.runs, *a.more])
    domains = sorted({d for d, _ in runs})
    for domain in domains:
        mine = runs.get((domain, a.method))
        if not mine:
            print(f"\n{domain}: no runs of {a.method!r}")
            continue
        print(f"\n### {domain}: {a.method} ({len(mine)} runs, seeds {sorted(mine)})\n")
        print("| other method | paired seeds | other | this | this - other [95% CI] | paired t p |")
        print("|---|---:|---:|---:|---:|---:|")
        for (d, method), theirs in sorted(runs.items()):
            if d != domain or method == a.method:
                continue
            seeds = sorted(set(mine) & set(theirs))
            if len(seeds) < 2:
                continue
            x = np.array([mine[s] for s in seeds])
            y = np.array([theirs[s] for s in seeds])
            diff = x - y
            half = stats.t.ppf(0.975, diff.size - 1) * diff.std(ddof=1) / np.sqrt(diff.size)
            pval = stats.ttest_rel(x, y).pvalue
            print(
                f"| {method} | {len(seeds)} | {y.mean():,.2f} | {x.mean():,.2f} | "
                f"{diff.mean():+,.2f} [{diff.mean() - half:+,.2f}, {diff.mean() + half:+,.2f}] | "
                f"{pval:.2g} |"
            )


if __name__ == "__main__":
    main()
