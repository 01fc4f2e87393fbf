"""What `import evalloc` costs beyond the libraries it cannot do without.

Each repeat runs two fresh interpreters: one imports numpy, numba and gymnasium (the
baseline: evalloc's allocators and domains are numba kernels over numpy arrays behind
gymnasium's interfaces), the other imports the same three and then ``evalloc``,
``evalloc.allocators`` and ``evalloc.adapters``. Both times are wall-clock inside the
interpreter (``time.perf_counter`` around the imports), so interpreter start-up is not
counted. The medians and their difference are printed; the target of issue 23 is a
difference of at most 0.3 s. Every run also lists which heavy or optional modules the
import loaded (there should be none).

Run:  python benchmarks/import_time.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

BASELINE = "numpy, numba, gymnasium"
EVALLOC = "evalloc, evalloc.allocators, evalloc.adapters"
# Loaded only by the functions or adapters that need them.
HEAVY = ("scipy.stats", "scipy.spatial", "torch", "ray", "nevergrad", "neat", "evotorch")
HEAVY += ("deap", "matplotlib", "pandas", "cma", "filterpy")

_PROGRAM = """
import json, sys, time
t0 = time.perf_counter()
import {baseline}
t1 = time.perf_counter()
{extra}
t2 = time.perf_counter()
heavy = [m for m in {heavy!r} if m in sys.modules]
print(json.dumps({{"baseline": t1 - t0, "evalloc": t2 - t1, "heavy": heavy}}))
"""


def measure(with_evalloc: bool) -> dict:
    """Time the imports in a fresh interpreter; returns the seconds and heavy modules."""
    extra = f"import {EVALLOC}" if with_evalloc else "pass"
    code = _PROGRAM.format(baseline=BASELINE, extra=extra, heavy=HEAVY)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=os.environ
    )
    return json.loads(out.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="fresh interpreters per case")
    args = parser.parse_args()
    measure(True)  # warm the file-system cache and numba's on-disk cache once
    base, total, own, heavy = [], [], [], set()
    for _ in range(args.repeats):
        base.append(measure(False)["baseline"])
        run = measure(True)
        total.append(run["baseline"] + run["evalloc"])
        own.append(run["evalloc"])
        heavy.update(run["heavy"])
    b, t = statistics.median(base), statistics.median(total)
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"import {BASELINE}: median {b:.3f} s over {args.repeats} fresh interpreters")
    print(f"import {BASELINE}; import {EVALLOC}: median {t:.3f} s")
    print(f"evalloc's own cost: {t - b:.3f} s (target: at most 0.300 s); timed inside the")
    print(f"  same interpreters, after the baseline: median {statistics.median(own):.3f} s")
    print(f"heavy or optional modules loaded: {', '.join(sorted(heavy)) or 'none'}")


if __name__ == "__main__":
    main()
