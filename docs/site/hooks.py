"""mkdocs hooks of evalloc's documentation site (mkdocs.yml: ``hooks``).

- The home page is the README, read at build time (so the site never holds a stale
  copy), with its links to files under ``docs/`` made relative to the site and its
  links to files outside ``docs/`` (examples, sources) shown as paths.
- The API reference is one page per public module of the package, generated at build
  time from the package's files, so a new module gets its page without anyone
  remembering to add it; mkdocstrings renders each from its docstrings.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "evalloc"
LINK = re.compile(r"\[([^\]]*)\]\((?!https?:|#|mailto:)([^)\s]+)\)")


def public_modules() -> list[str]:
    """Every module of the package whose dotted name has no part starting with ``_``."""
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if not any(p.startswith("_") for p in parts):
            names.append(".".join(parts))
    return names


def _api_page(module: str) -> str:
    return f"# `{module}`\n\n::: {module}\n"


def _readme() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")

    def link(match: re.Match[str]) -> str:
        label, target = match.group(1), match.group(2)
        if target.startswith("docs/"):
            return f"[{label}]({target[len('docs/') :]})"
        return label if label.strip("`") == target else f"{label} (`{target}`)"

    return LINK.sub(link, text)


def on_files(files: Files, config: Any) -> Files:
    """Add the home page and the API pages as generated files."""
    files.append(File.generated(config, "index.md", content=_readme()))
    for module in public_modules():
        path = "api/" + module.replace(".", "/") + ".md"
        files.append(File.generated(config, path, content=_api_page(module)))
    return files


def on_config(config: Any) -> Any:
    """Put the API pages into the navigation, grouped by package."""
    groups: dict[str, list[Any]] = {}
    for module in public_modules():
        top = ".".join(module.split(".")[:2])
        groups.setdefault(top, []).append({module: "api/" + module.replace(".", "/") + ".md"})
    nav = config["nav"]
    for entry in nav:
        if isinstance(entry, dict) and "API reference" in entry:
            entry["API reference"] = [{top: pages} for top, pages in groups.items()]
    return config
