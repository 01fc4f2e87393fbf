"""Every example runs to the end, at a tiny size, and prints what its docstring promises.

The examples are how most users meet the toolkit; an example broken by a change of the
API would otherwise only be found by the next user who runs it. The sizes here check
that the code runs, not its numbers (those are the benchmarks' and the README's).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SMALL_NEAT = "--generations 1 --episodes-per-generation 200 --population 10"

# example -> (its arguments, a text its output must hold, the modules it needs)
CASES = {
    "01_bandit_allocators.py": (
        "--generations 1 --families gaussian --out {tmp}/bandits.png",
        "saved",
        (),
    ),
    "02_pycma_drop_in.py": ("", "pycma's final mean over 1,000 further episodes", ("cma",)),
    "03_nevergrad_adapter.py": ("", "champion over 1,000 further episodes", ("nevergrad",)),
    "04_neat_python_adapter.py": ("", "best genome over 1,000 further episodes", ("neat",)),
    "05_gymnasium_torch_general_path.py": (
        "--generations 2",
        "champion over 20 further episodes",
        ("torch",),
    ),
    "06_compare_searchers.py": (
        f"{SMALL_NEAT} --runs 2 --champion-episodes 10 --domains mountain-car "
        "--searchers neat cma --allocators uniform ie --versus neat",
        "mountain-car",
        ("cma",),
    ),
    "07_beyond_the_paper.py": ("--generations 1", "thompson + lineage prior", ()),
    "08_neat_paper_allocators.py": (
        "--runs 1 --generations 1 --out {tmp}/results",
        "report:",
        (),
    ),
    "09_evotorch_adapter.py": (
        "--seeds 2 --generations 1 --population 6 --episodes-per-solution 2 "
        "--champion-episodes 5 --domains mountain-car --searchers SNES",
        "IE - own (paired)",
        ("evotorch",),
    ),
    "10_deap_adapter.py": (
        "--seeds 2 --generations 1 --population 6 --episodes-per-individual 2 "
        "--champion-episodes 5 --domains mountain-car",
        "IE - own (paired)",
        ("deap",),
    ),
}


def test_every_example_has_a_case():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_example_runs(name, tmp_path):
    arguments, expected, needs = CASES[name]
    for module in needs:
        pytest.importorskip(module)
    command = [sys.executable, str(EXAMPLES / name)]
    command += arguments.replace("{tmp}", str(tmp_path)).split()
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    assert "Traceback" not in done.stderr, done.stderr[-4000:]
    assert expected in done.stdout, done.stdout[-2000:]


UNGUARDED = """
from evalloc.experiments import Component, Grid, make_backend, run_grid

grid = Grid(domains=("mountain-car",), searchers=(Component("neat"),),
            allocators=(Component("uniform"),), seeds=(0,), population=4, generations=1,
            episodes_per_generation=20, champion_episodes=0)
run_grid(grid.configs(), "results", backend=make_backend("processes", workers=1))
print("finished")
"""


def test_a_script_without_the_main_guard_is_told_to_add_it(tmp_path):
    # Example 08 once ran its grid at the top level: every spawned worker re-ran it and
    # died on the results folder's lock, blaming "another evalloc process".
    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED)
    done = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert done.returncode != 0 and "finished" not in done.stdout
    last = done.stderr.strip().splitlines()[-1]
    assert 'must do so under `if __name__ == "__main__":`' in last, done.stderr[-3000:]
    assert "another evalloc process" not in done.stderr, done.stderr[-3000:]
