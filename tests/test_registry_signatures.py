"""Every registered allocator and searcher shows its parameters to ``inspect``,
``help()`` and notebooks, and refuses a bad argument with one clear line (prior hooks
too, in the same words)."""

from __future__ import annotations

import importlib.util
import inspect

import pytest

from evalloc.allocators import ALLOCATORS, allocator_params, make_allocator
from evalloc.core import checks
from evalloc.priors import PRIORS, make_prior
from evalloc.searchers import SEARCHERS, searcher_params

HIDDEN = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)


@pytest.mark.parametrize("name", sorted(ALLOCATORS))
def test_an_allocator_class_shows_its_constructor_parameters(name):
    cls = ALLOCATORS[name]
    shown = inspect.signature(cls).parameters
    assert not any(p.kind in HIDDEN for p in shown.values()), shown
    assert list(shown) == list(allocator_params(name))
    assert str(inspect.signature(cls)) in _help_text(cls)


def test_interval_estimation_shows_alpha_and_its_default():
    shown = inspect.signature(ALLOCATORS["ie"]).parameters
    assert shown["alpha"].default == 20.0
    assert shown["std_estimate"].default == "own"


@pytest.mark.parametrize("name", sorted(ALLOCATORS))
def test_a_bad_argument_to_an_allocator_class_is_one_value_error(name):
    cls = ALLOCATORS[name]
    with pytest.raises(ValueError, match=rf"{cls.__name__} has no parameter bogus; allowed: "):
        cls(bogus=1)
    with pytest.raises(ValueError, match=rf"allocator {name!r} has no parameter bogus; allowed: "):
        make_allocator(name, bogus=1)
    with pytest.raises(ValueError, match=rf"{cls.__name__}: too many positional arguments"):
        cls(*range(len(allocator_params(name)) + 1))


def test_make_allocators_docstring_names_every_registered_allocator():
    doc = make_allocator.__doc__ or ""
    for name in ALLOCATORS:
        assert f'"{name}"' in doc


@pytest.mark.parametrize("name", sorted(SEARCHERS))
def test_a_searcher_class_shows_its_constructor_parameters(name):
    entry = SEARCHERS[name]
    if not all(importlib.util.find_spec(m) for m in entry.requires):
        pytest.skip(f"the {entry.extra!r} extra is not installed")
    shown = inspect.signature(entry.load()).parameters
    assert not any(p.kind in HIDDEN for p in shown.values()), shown
    assert {"n_inputs", "n_outputs", "rng", "population"} <= set(shown)
    if name != "neat":  # NEAT takes its settings as one NEATConfig
        assert set(searcher_params(name)) <= set(shown)


def _help_text(obj: object) -> str:
    import pydoc

    return pydoc.render_doc(obj, renderer=pydoc.plaintext)


@pytest.mark.parametrize("name", sorted(PRIORS))
def test_a_bad_argument_to_a_prior_hook_is_worded_as_for_allocators_and_searchers(name):
    """One wording (core.checks.keyword_problem) for every registry, priors included."""
    with pytest.raises(ValueError) as refused:
        make_prior(name, bogus=1)
    allowed = {
        key: p for key, p in inspect.signature(PRIORS[name]).parameters.items() if key != "self"
    }
    assert str(refused.value) == (
        f"prior {name!r} has no parameter bogus; allowed: {checks.parameter_list(allowed)}"
    )
    assert "inflate=1.0" in str(refused.value)  # the defaults are listed
