"""One set of argument checks, one message style, for every public entry point.

Each check returns the value in its canonical type or raises ``ValueError`` whose
message names the argument, says what is allowed, and shows what was given::

    n = checks.integer(n_candidates, "n_candidates", low=1)
    tau = checks.real(tau, "tau", low=0, low_open=True)
    rng = checks.generator(rng)

Messages read ``"<name> must be <what is allowed>, got <repr of the value>"``. Bools are
never accepted as numbers (``True`` is an ``int`` in Python, but never what a user
meant by a count), and strings are never coerced. Hyperparameters are checked once, in
constructors; hot loops carry no checks.
"""

from __future__ import annotations

import inspect
import math
import operator
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np


def integer(
    value: Any,
    name: str,
    *,
    low: int | None = None,
    high: int | None = None,
    why: str | None = None,
) -> int:
    """``value`` as a Python int, within ``[low, high]`` where given.

    Accepts ints and numpy integers (anything with ``__index__`` but bool). ``why``, if
    given, is said in parentheses after what is allowed (what the argument means).

    Raises:
        ValueError: for a bool, a float, a string, or a value out of range.
    """
    allowed = _explained(_integer_range(low, high), why)
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be {allowed}, got {value!r}") from None
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{name} must be {allowed}, got {v}")
    return v


def real(
    value: Any,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    why: str | None = None,
) -> float:
    """``value`` as a finite Python float, within the given bounds.

    Accepts ints, floats and numpy numbers; ``low_open``/``high_open`` exclude the bound;
    ``why`` as in :func:`integer`.

    Raises:
        ValueError: for a bool, a string, NaN, an infinity, or a value out of range.
    """
    allowed = _explained(_real_range(low, high, low_open, high_open), why)
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be {allowed}, got {v}")
    too_low = low is not None and (v <= low if low_open else v < low)
    too_high = high is not None and (v >= high if high_open else v > high)
    if too_low or too_high:
        raise ValueError(f"{name} must be {allowed}, got {v!r}")
    return v


def probability(value: Any, name: str, why: str | None = None) -> float:
    """``value`` as a float in ``[0, 1]``."""
    return real(value, name, low=0.0, high=1.0, why=why)


def boolean(value: Any, name: str) -> bool:
    """``value`` if it is a bool (Python or numpy); never a truthy stand-in."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def one_of(value: Any, name: str, allowed: Iterable[Any]) -> Any:
    """``value`` if it is one of ``allowed``; the message lists them."""
    options = tuple(allowed)
    try:
        known = value in options
    except TypeError:  # an unhashable value cannot be any of the options
        known = False
    if not known:
        listed = ", ".join(repr(o) for o in options)
        raise ValueError(f"{name} must be one of {listed}, got {value!r}")
    return value


def generator(value: Any, name: str = "rng") -> np.random.Generator:
    """``value`` if it is a ``numpy.random.Generator``: randomness is always explicit."""
    if not isinstance(value, np.random.Generator):
        raise ValueError(
            f"{name} must be a numpy.random.Generator (np.random.default_rng(seed)), got {value!r}"
        )
    return value


def instance(value: Any, name: str, kind: type | tuple[type, ...], what: str) -> Any:
    """``value`` if it is an instance of ``kind``; ``what`` says it in words."""
    if not isinstance(value, kind):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return value


def keyword_problem(
    owner: str, given: Iterable[str], allowed: Mapping[str, inspect.Parameter]
) -> str | None:
    """What is wrong with keyword arguments ``given`` for ``owner``'s parameters
    ``allowed``, or None: an unknown name first, else a missing one without a default.

    The one wording for every constructor and registry (allocators, searchers): the
    message lists what is allowed, with the defaults::

        Softmax has no parameter temperature; allowed: tau
        allocator 'ie' needs alpha (no default); allowed: alpha

    Args:
        owner: who takes the parameters, as the message names it.
        given: the keyword names passed.
        allowed: the parameters (name to ``inspect.Parameter``; ``self`` excluded).
    """
    names = set(given)
    listed = parameter_list(allowed)
    unknown = sorted(names - set(allowed))
    if unknown:
        return f"{owner} has no parameter {', '.join(unknown)}; allowed: {listed}"
    missing = [k for k, p in allowed.items() if p.default is p.empty and k not in names]
    if missing:
        return f"{owner} needs {', '.join(missing)} (no default); allowed: {listed}"
    return None


def parameter_list(allowed: Mapping[str, inspect.Parameter]) -> str:
    """``"alpha=20, beta"``: the parameters with their defaults, as messages list them
    (``"none"`` for no parameter)."""
    listed = ", ".join(
        p.name if p.default is p.empty else f"{p.name}={p.default!r}" for p in allowed.values()
    )
    return listed or "none"


def keywords(owner: str, given: Iterable[str], allowed: Mapping[str, inspect.Parameter]) -> None:
    """Raise the ``ValueError`` of :func:`keyword_problem`, if there is one."""
    problem = keyword_problem(owner, given, allowed)
    if problem is not None:
        raise ValueError(problem)


def _explained(allowed: str, why: str | None) -> str:
    return allowed if why is None else f"{allowed} ({why})"


def _integer_range(low: int | None, high: int | None) -> str:
    if low is not None and high is not None:
        return f"an integer in {low} .. {high}"
    if low == 1:
        return "a positive integer"
    if low is not None:
        return f"an integer >= {low}"
    if high is not None:
        return f"an integer <= {high}"
    return "an integer"


def _real_range(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    if low is not None and high is not None:
        left, right = "(" if low_open else "[", ")" if high_open else "]"
        return f"a real number in {left}{low:g}, {high:g}{right}"
    if low is not None:
        if low == 0 and low_open:
            return "a positive real number"
        return f"a real number {'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"a real number {'<' if high_open else '<='} {high:g}"
    return "a finite real number"
