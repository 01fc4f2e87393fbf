"""Every script under benchmarks/ runs, at a tiny size: a smoke test, not a measurement.

Adding a benchmark is one line here: its file name and the arguments of a tiny run.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
TINY: dict[str, str] = {  # script: the arguments of a tiny run
    "allocator_comparison.py": "bandits --seeds 2 --kalman-seeds 2",
    "allocator_overhead.py": "--generations 1",
    "budget_rules.py": "--episodes 800 --seeds 1-1 --workers 1 --domains mountain-car",
    "domain_throughput.py": "--seconds 0.02 --repeats 1",
    "import_time.py": "--repeats 1",
    "neat_generation.py": "--fraction 0.01",
    "noise_structure.py": "bandits --seeds 2",
    "peers.py": "bandits --seeds 2 --tune-seeds 1 --arms 4 --budget 30",
    "peers_search.py": "cma --episodes 800 --seeds 1 --design-seeds 1 --workers 1 "
    "--domains mountain-car",
    "protocol_pairs.py": "--method ie",
    "protocol_records.py": "--generations 1 --domains scheduling --methods ie",
    "protocol_speed.py": "--generations 2 --episodes 150 --champion 10 --population 10 "
    "--allocators ie-own thompson kalman",
    "reference_policies.py": "--episodes 5 --kernel-episodes 200",
    "scheduling_kernel.py": "--episodes 20 --repeats 1",
    "validation_overhead.py": "--generations 1",
    "warm_start.py": "--reuse-cache --domains scheduling --allocators ie kalman",
}


#: Parts of a script beyond its TINY run, each with the arguments of a tiny run.
MORE_PARTS: list[tuple[str, str]] = [
    ("noise_structure.py", "frozen --neat-seeds 1 --at 1 --population 6 --episodes 100"),
    ("noise_structure.py", "selection --neat-seeds 1 --at 1 --population 6 --episodes 100"),
    (
        "noise_structure.py",
        "handoff --neat-seeds 1,2 --generations 2 --population 6 --episodes 100",
    ),
]


def _run(script: str, args: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(BENCHMARKS.parent), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), *args.split()],
        capture_output=True,
        text=True,
        env=env,
        cwd=BENCHMARKS.parent,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip(), f"{script} printed nothing"


def test_every_benchmark_has_a_smoke_run() -> None:
    scripts = sorted(p.name for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_"))
    assert scripts == sorted(TINY), "add the new script to TINY with the arguments of a tiny run"


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(TINY))
def test_the_benchmark_runs_at_a_tiny_size(script: str) -> None:
    _run(script, TINY[script])


@pytest.mark.slow
@pytest.mark.parametrize(("script", "args"), MORE_PARTS)
def test_more_parts_run_at_a_tiny_size(script: str, args: str) -> None:
    _run(script, args)
