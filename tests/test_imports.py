"""Importing evalloc costs little: heavy and optional libraries load only when used.

Each check runs in a fresh interpreter, since this test process has long imported
everything. benchmarks/import_time.py measures the time; these tests pin down the
modules, which is what the time depends on.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import norm

from evalloc.allocators.interval_estimation import IntervalEstimation

# Optional dependencies (extras) and the statistics package of the report.
NOT_ON_IMPORT = ("torch", "ray", "nevergrad", "neat", "evotorch", "deap", "cma", "filterpy")
NOT_ON_IMPORT += ("matplotlib", "pandas", "scipy.stats", "scipy.spatial")


def _loaded_after(statement: str) -> list[str]:
    code = (
        f"import json, sys\n{statement}\n"
        f"print(json.dumps([m for m in {NOT_ON_IMPORT!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.mark.parametrize(
    "statement",
    [
        "import evalloc, evalloc.allocators, evalloc.adapters",
        "import evalloc.searchers, evalloc.domains, evalloc.runtime",
        "from evalloc.allocators import make_allocator; make_allocator('ie'); make_allocator('kg')",
    ],
)
def test_import_loads_no_optional_or_heavy_library(statement: str) -> None:
    assert _loaded_after(statement) == [], f"`{statement}` imported them"


def test_interval_estimation_z_is_scipys_normal_quantile_to_the_last_bit() -> None:
    # scipy.special.ndtri replaced scipy.stats.norm.ppf; the choices depend on z only.
    for alpha in [*np.linspace(0.01, 99.99, 2001), 20.0, 5.0, 10.0, 50.0]:
        q = 0.5 + (100.0 - float(alpha)) / 200.0
        assert IntervalEstimation(alpha=float(alpha)).z == float(norm.ppf(q)), alpha
