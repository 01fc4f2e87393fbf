"""benchmarks/peers_search.py at a tiny size: every method runs and the tables print."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("cma")
pytest.importorskip("nevergrad")

ROOT = Path(__file__).resolve().parents[1]


def load_benchmark():
    spec = importlib.util.spec_from_file_location(
        "peers_search", ROOT / "benchmarks/peers_search.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["peers_search"] = module
    spec.loader.exec_module(module)
    return module


def test_the_cma_part_runs_every_method_and_prints_paired_tables(tmp_path, capsys):
    bench = load_benchmark()
    cache = tmp_path / "cache.jsonl"
    argv = ["cma", "--episodes", "120", "--seeds", "2", "--design-seeds", "1"]
    argv += ["--workers", "1", "--allocators", "thompson", "--fixed-allocators", "ie"]
    argv += ["--sweep", "20", "40", "--domains", "scheduling", "--cache", str(cache)]
    bench.main(argv)
    out = capsys.readouterr().out
    for method in (*bench.PEERS, "evalloc-adaptive-thompson"):
        assert f"| {method} |" in out or f"| **{method}** |" in out, method
    assert "oracle fixed = evalloc-fixed-ie-" in out and "| evalloc-fixed-ie-" in out
    outcomes = cache.read_text().splitlines()
    # design: the sweep and the adaptive run; held out: adaptive, the oracle, the peers
    assert len(outcomes) == 1 * 3 + 2 * 6
    bench.main(argv)  # a second time everything comes from the cache
    assert cache.read_text().splitlines() == outcomes
    assert capsys.readouterr().out.count("| racing |") == 1


def test_the_neat_part_runs_both_budgets(capsys):
    bench = load_benchmark()
    argv = ["neat", "--episodes", "60", "--population", "10", "--seeds", "2", "--workers", "1"]
    bench.main([*argv, "--domains", "mountain-car"])
    out = capsys.readouterr().out
    assert "| **neat-adaptive** |" in out and "| neat-fixed |" in out
