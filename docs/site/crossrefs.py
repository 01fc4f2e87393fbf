"""A griffe extension: the docstrings' Sphinx roles become checked links of the site.

evalloc's docstrings name other objects the Sphinx way (``:func:`~evalloc.x.f```,
``:class:`Network```, ``:meth:`.select```), which reads well in ``help()`` and in an
editor; mkdocstrings renders Google-style docstrings as Markdown, where such a role is
plain text. Before rendering, this extension resolves each role's name as Python would
from the docstring's own scope (the object, its parents, their imports; griffe's
``Object.resolve``) and writes it as an autorefs link to the object's canonical path, so
it links to the page that documents it. A name that resolves to nothing in the package
is a stale reference: it is logged as a warning under ``mkdocs``, which the strict build
(mkdocs.yml) turns into a failure. Private objects (a part starting with ``_``) are
checked but shown as code: the site does not document them. Names outside the package
(``numpy.random.Generator``) are shown as code, unchecked.

Loaded by mkdocs.yml (the python handler's ``extensions``).
"""

from __future__ import annotations

import builtins
import logging
import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:func|class|meth|mod|attr|data|exc|obj):`(~?)([^`]+)`")
PACKAGE = "evalloc"
# Under "mkdocs": mkdocs counts these warnings, and --strict fails on them.
log = logging.getLogger("mkdocs.plugins.evalloc.crossrefs")


class SphinxRoles(griffe.Extension):
    """Rewrite every docstring's roles into autorefs links, once the package is loaded."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        if pkg.name != PACKAGE:
            return
        for obj in _objects(pkg):
            if obj.docstring is not None:
                obj.docstring.value = ROLE.sub(
                    # A name wrapped across lines is one name.
                    lambda m, obj=obj: _link(obj, "".join(m.group(2).split()), bool(m.group(1))),
                    obj.docstring.value,
                )


def _objects(obj: griffe.Object) -> list[griffe.Object]:
    """``obj`` and every object defined in it (not the names it imports)."""
    found = [obj]
    for member in obj.members.values():
        if not member.is_alias:
            found.extend(_objects(member))  # type: ignore[arg-type]
    return found


def _link(scope: griffe.Object, name: str, short: bool) -> str:
    shown = f"`{name.rsplit('.', 1)[-1] if short else name.lstrip('.')}`"
    target = _resolve(scope, name)
    if target is None:
        if name.split(".")[0] == PACKAGE or not _is_external(name):
            log.warning(
                "%s: the docstring names %r, which is nothing in %s (a stale reference?)",
                scope.path,
                name,
                PACKAGE,
            )
        return shown
    if any(part.startswith("_") for part in target.split(".")) or not _rendered(target, scope):
        return shown  # checked, but the site has no entry for it to link to
    return f"[{shown}][{target}]"


def _rendered(path: str, scope: griffe.Object) -> bool:
    """Whether the site documents ``path``: mkdocs.yml renders no object without a
    docstring (``show_if_no_docstring: false``), a module's constants among them."""
    obj = _lookup(scope.modules_collection, path)
    return obj is not None and (obj.is_module or bool(obj.docstring))


def _resolve(scope: griffe.Object, name: str) -> str | None:
    """The canonical path of the object ``name`` means in ``scope``, or None."""
    name = name.lstrip(".")  # Sphinx's leading dot: look from the current scope
    first, _, rest = name.partition(".")
    start = _inherited(scope, first)
    if start is None:
        try:
            start = scope.resolve(first) if first != PACKAGE else PACKAGE
        except griffe.NameResolutionError:
            return None
    path = f"{start}.{rest}" if rest else start
    if not path.startswith(PACKAGE + ".") and path != PACKAGE:
        return None
    obj = _lookup(scope.modules_collection, path)
    if obj is None:
        return None
    try:
        return obj.canonical_path
    except griffe.AliasResolutionError:
        return None


def _inherited(scope: griffe.Object, name: str) -> str | None:
    """A member named alone in a class's or a method's docstring, inherited ones too
    (``Object.resolve`` sees only the class's own)."""
    cls = scope if scope.is_class else scope.parent
    if cls is None or not cls.is_class:
        return None
    try:
        member = cls.all_members.get(name)  # type: ignore[union-attr]
        return None if member is None else member.path
    except griffe.AliasResolutionError:
        return None


def _lookup(collection: Any, path: str) -> griffe.Object | None:
    try:
        return collection[path]
    except (KeyError, griffe.AliasResolutionError, ValueError):
        return None


def _is_external(name: str) -> bool:
    """A name of another package (``numpy.random.Generator``) or a builtin
    (``ValueError``): shown, not checked."""
    first = name.lstrip(".").split(".")[0]
    return hasattr(builtins, first) or ("." in name.lstrip(".") and first != PACKAGE)
