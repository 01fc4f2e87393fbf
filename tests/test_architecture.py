"""The floors of docs/design.md: no module imports from a floor above its own.

Reads the imports of every module of the package (including imports inside functions,
which are dependencies too) and checks each against the floor plan. Within floor 2 the
three families (allocators, searchers, domains) stay independent of each other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import evalloc

PACKAGE = Path(evalloc.__file__).parent

# The floor plan of docs/design.md, by module prefix (the longest matching prefix wins).
FLOORS = {
    "evalloc.core": 0,
    "evalloc.paper": 0,
    "evalloc.networks": 1,
    "evalloc.policies": 1,
    "evalloc.allocators": 2,
    "evalloc.searchers": 2,
    "evalloc.domains": 2,
    "evalloc.priors": 3,
    "evalloc.runtime": 4,
    "evalloc.adapters": 4,
    "evalloc.bandits": 4,
    "evalloc.experiments": 5,
    "evalloc.testing": 5,
    "evalloc.cli": 6,  # the package: parser, configs, commands, shell
    "evalloc": 6,  # the package's __init__ registers the domains on import
}
INDEPENDENT_FAMILIES = ("evalloc.allocators", "evalloc.searchers", "evalloc.domains")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _prefix(module: str) -> str:
    best = max((p for p in FLOORS if module == p or module.startswith(p + ".")), key=len)
    return best


def _imports(path: Path, module: str) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                name = f"{base}.{node.module}" if node.module else base
            else:
                name = node.module or ""
            # "from evalloc import paper" imports the module evalloc.paper; a name that
            # is not a module is imported from the module `name` itself.
            subs = {f"{name}.{a.name}" for a in node.names}
            modules = {m for m in subs if _known_module(m)}
            found.update(modules)
            if len(modules) < len(subs):
                found.add(name)
    # Every import runs the root package's __init__ anyway; what it exports
    # (__version__) is not a dependency on a floor.
    return {m for m in found if m.startswith("evalloc.")}


def _known_module(name: str) -> bool:
    path = PACKAGE.parent.joinpath(*name.split("."))
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_has_a_floor():
    for path in MODULES:
        assert _prefix(_module_name(path)) in FLOORS


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_no_import_points_up(path):
    module = _module_name(path)
    floor = FLOORS[_prefix(module)]
    for imported in _imports(path, module):
        if not _known_module(imported):
            continue  # a name imported from a module, not a module
        target = _prefix(imported)
        assert FLOORS[target] <= floor, (
            f"{module} (floor {floor}) imports {imported} (floor {FLOORS[target]})"
        )
        mine = next((f for f in INDEPENDENT_FAMILIES if module.startswith(f)), None)
        theirs = next((f for f in INDEPENDENT_FAMILIES if imported.startswith(f)), None)
        assert mine is None or theirs is None or mine == theirs, (
            f"{module} imports {imported}: allocators, searchers and domains are independent"
        )


def test_the_check_sees_an_upward_import(tmp_path):
    """The checker itself: a floor-0 module importing the runtime is caught."""
    fake = PACKAGE / "core" / "checks.py"
    source = fake.read_text(encoding="utf-8") + "\nfrom evalloc.experiments import grid\n"
    probe = tmp_path / "checks.py"
    probe.write_text(source, encoding="utf-8")
    imported = _imports(probe, "evalloc.core.checks")
    upward = [m for m in imported if FLOORS[_prefix(m)] > FLOORS[_prefix("evalloc.core.checks")]]
    assert upward == ["evalloc.experiments.grid"]


# The rooms of experiments/storage/ in the order of docs/design.md ("One interface for
# the runner"): each imports only rooms before it, and the runner only the package.
STORAGE_ROOMS = (
    "run_format",
    "crash_safe",
    "verify",
    "finding",
    "ownership",
    "report_folder",
    "locks",
    "space",
    "writing",
    "run_store",
)
STORAGE = "evalloc.experiments.storage"


def test_the_storage_rooms_import_only_rooms_before_them():
    listed = sorted(p.stem for p in (PACKAGE / "experiments" / "storage").glob("[!_]*.py"))
    assert listed == sorted(STORAGE_ROOMS)
    for i, room in enumerate(STORAGE_ROOMS):
        path = PACKAGE / "experiments" / "storage" / f"{room}.py"
        used = {m for m in _imports(path, f"{STORAGE}.{room}") if m.startswith(STORAGE + ".")}
        later = {f"{STORAGE}.{r}" for r in STORAGE_ROOMS[i:]}
        assert not used & later, f"storage.{room} imports {sorted(used & later)}"


def test_the_runner_uses_storage_through_the_package_only():
    path = PACKAGE / "experiments" / "runner.py"
    used = {m for m in _imports(path, "evalloc.experiments.runner") if m.startswith(STORAGE)}
    assert used == {STORAGE}
