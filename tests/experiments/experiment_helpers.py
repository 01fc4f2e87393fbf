"""Small grids and folder comparisons shared by the experiment tests."""

import json
from pathlib import Path

from evalloc.experiments.grid import Component, Grid

TIMING_KEYS = ("wall_seconds", "generation_wall_seconds")


def small_grid(
    seeds=(0, 1), generations=2, episodes_per_generation=40, searchers=("neat",)
) -> Grid:
    """Both domains, three allocators, tiny runs: a second or so per run."""
    return Grid(
        domains=("mountain-car", "scheduling"),
        searchers=tuple(Component(s) for s in searchers),
        allocators=(Component("uniform"), Component("softmax"), Component("ie")),
        seeds=tuple(seeds),
        population=8,
        generations=generations,
        episodes_per_generation=episodes_per_generation,
        champion_episodes=10,
    )


def folder_contents(results: Path) -> dict[str, dict[str, object]]:
    """Every run folder's files (bytes), with summary.json minus its timing fields."""
    out: dict[str, dict[str, object]] = {}
    for folder in sorted(p for p in Path(results).iterdir() if p.is_dir()):
        if folder.name == "report":
            continue
        files: dict[str, object] = {}
        for path in sorted(folder.iterdir()):
            if path.name == "summary.json":
                summary = json.loads(path.read_text())
                for key in TIMING_KEYS:
                    summary.pop(key)
                files[path.name] = summary
            else:
                files[path.name] = path.read_bytes()
        out[folder.name] = files
    return out
