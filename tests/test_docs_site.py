"""The documentation site builds with warnings as errors, and a broken link fails it.

`mkdocs build --strict` (mkdocs.yml) renders README.md as the home page, docs/ and the
API reference of every public module (docs/site/hooks.py generates one page each).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs" / "site"))
pytest.importorskip("mkdocstrings", reason="the docs extra builds the site")
from hooks import public_modules  # noqa: E402


def _build(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            # not -q: mkdocs then drops its warnings before --strict counts them
            "-f",
            str(config),
            "-d",
            str(site),
        ],
        capture_output=True,
        text=True,
        cwd=config.parent,
        timeout=600,
    )


def test_the_site_builds_strictly_with_a_page_for_every_public_module(tmp_path):
    out = _build(ROOT / "mkdocs.yml", tmp_path / "site")
    assert out.returncode == 0, out.stderr[-4000:]
    modules = public_modules()
    assert "evalloc.testing" in modules and "evalloc.experiments.results" in modules
    for module in modules:
        page = tmp_path / "site" / "api" / (module.replace(".", "/") + ".html")
        assert page.is_file(), module
    testing = (tmp_path / "site" / "api" / "evalloc" / "testing.html").read_text()
    assert "check_allocator" in testing  # rendered from the docstrings
    runtime = (tmp_path / "site" / "api" / "evalloc" / "runtime.html").read_text()
    # A docstring's :class:`GenerationRunner` is a link to the page that documents it.
    assert 'href="runtime/compiled.html#evalloc.runtime.compiled.GenerationRunner"' in runtime
    home = (tmp_path / "site" / "index.html").read_text()
    assert "Testing your own allocator" in home and 'href="design.html"' in home


def test_a_broken_link_fails_the_build(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# Home\n\nSee [the design](design.md).\n")
    config = tmp_path / "mkdocs.yml"
    config.write_text("site_name: t\nstrict: true\n")
    out = _build(config, tmp_path / "site")
    assert out.returncode != 0
    assert "design.md" in out.stderr


def test_a_stale_reference_in_a_docstring_fails_the_build(tmp_path):
    """docs/site/crossrefs.py resolves every Sphinx role of the package's docstrings."""
    package = tmp_path / "evalloc"
    package.mkdir()
    (package / "__init__.py").write_text(
        '"""A package.\n\nSee :func:`~evalloc.helper` and :func:`renamed_long_ago`."""\n\n\n'
        'def helper():\n    """Help."""\n'
    )
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text("# API\n\n::: evalloc\n")
    site_config = ROOT / "docs" / "site" / "crossrefs.py"
    config = tmp_path / "mkdocs.yml"
    config.write_text(
        "site_name: t\nstrict: true\nplugins:\n  - mkdocstrings:\n      handlers:\n"
        "        python:\n          paths: [.]\n          options:\n"
        f"            extensions: ['{site_config}:SphinxRoles']\n"
    )
    out = _build(config, tmp_path / "site")
    assert out.returncode != 0
    assert "renamed_long_ago" in out.stderr and "stale reference" in out.stderr
    assert "helper'" not in out.stderr  # the one that exists passed
