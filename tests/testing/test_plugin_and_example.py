"""The pytest plugin is declared, loads from its entry point, and the example file passes.

The example (examples/testing/test_my_allocator.py) is what a user copies; running it
here in a fresh pytest, with no -p option, shows that an installed evalloc gives its
fixtures and marker through the ``pytest11`` entry point.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "testing" / "test_my_allocator.py"


def test_the_entry_point_is_declared():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["entry-points"]["pytest11"] == {"evalloc": "evalloc.testing.pytest_plugin"}
    assert "testing" in project["optional-dependencies"]["all"][0]


def test_the_example_passes_with_the_installed_plugin(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "--strict-markers",
            "--rootdir",
            str(tmp_path),
            str(EXAMPLE),
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "6 passed" in out.stdout, out.stdout[-2000:]
