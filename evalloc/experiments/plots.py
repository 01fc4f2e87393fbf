"""The paper's Figures 4 and 5, per domain, as PNG files (matplotlib, ``plots`` extra).

Figure 4 plots the uniform moving average of the reward per episode over the last
1,000 episodes, Figure 5 the cumulative reward; one line per method, with a shaded
95% confidence band over runs (Student's t), as the paper's error bars.
:func:`plot_paired_differences` shows what those curves hide at their scale: each
method's cumulative reward minus a reference method's on the same seeds (common
random numbers), with the band over the pairs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from evalloc.experiments.aggregate import MethodRuns
from evalloc.experiments.statistics import mean_ci

DISPLAY_NAMES = {
    "uniform": "uniform (off-line NEAT)",
    "egreedy": "ε-greedy",
    "softmax": "softmax",
    "ie": "interval estimation",
}
DOMAIN_TITLES = {"mountain-car": "Mountain car", "scheduling": "Server job scheduling"}


def display_name(method: MethodRuns) -> str:
    """A method's legend entry (the paper's names for its allocators)."""
    if method.label == method.allocator:
        return DISPLAY_NAMES.get(method.allocator, method.label)
    return method.label


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise ValueError("figures need matplotlib: pip install 'evalloc[plots]'") from None
    matplotlib.use("Agg")  # files only, no display needed
    import matplotlib.pyplot as plt

    return plt


def plot_curves(
    methods: list[MethodRuns], which: str, path: Path, title: str | None = None
) -> Path:
    """Draw Figure 4 (``which="moving"``) or Figure 5 (``which="cumulative"``) for a domain.

    Args:
        methods: one domain's methods (:func:`~evalloc.experiments.aggregate.collect`).
        which: ``"moving"`` or ``"cumulative"``.
        path: the PNG file to write.
        title: the figure's title (the domain's name by default).

    Returns:
        ``path``.
    """
    if which not in ("moving", "cumulative"):
        raise ValueError(f"which must be 'moving' or 'cumulative', got {which!r}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    for method in methods:
        x = method.moving_x if which == "moving" else method.cumulative_x
        y = method.moving if which == "moving" else method.cumulative
        ci = mean_ci(y)
        (line,) = ax.plot(x, ci.mean, lw=1.2, label=f"{display_name(method)} (n={ci.n})")
        if ci.n > 1:
            ax.fill_between(x, ci.low, ci.high, color=line.get_color(), alpha=0.2, lw=0)
    domain = methods[0].domain if methods else ""
    name = DOMAIN_TITLES.get(domain, domain)
    if which == "moving":
        window = methods[0].window if methods else 0
        ax.set_ylabel(f"reward per episode\n(moving average over the last {window:,} episodes)")
        default_title = f"{name}: on-line reward (Figure 4)"
    else:
        ax.set_ylabel("cumulative reward")
        default_title = f"{name}: cumulative reward (Figure 5)"
    ax.set_xlabel("episodes")
    ax.set_title(title or default_title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right" if which == "moving" else "lower left", fontsize=8)
    ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 4))
    return _save(fig, path)


def paired_differences(method: MethodRuns, reference: MethodRuns) -> tuple[list[int], Any]:
    """The seeds both methods ran and, per such seed, ``method``'s cumulative reward curve
    minus ``reference``'s: (seeds, (runs, P) differences).

    The runs of one seed share the seed's episode starts (common random numbers), so the
    difference per seed is free of the noise both met.

    Raises:
        ValueError: when the two were not run with the same episodes.
    """
    import numpy as np

    if method.cumulative_x.shape != reference.cumulative_x.shape or not np.array_equal(
        method.cumulative_x, reference.cumulative_x
    ):
        raise ValueError(
            f"{method.label} and {reference.label} were run with different episodes; "
            "a paired difference needs the same protocol"
        )
    mine = {c.seed: k for k, c in enumerate(method.configs)}
    theirs = {c.seed: k for k, c in enumerate(reference.configs)}
    seeds = sorted(set(mine) & set(theirs))
    diff = np.array(
        [method.cumulative[mine[s]] - reference.cumulative[theirs[s]] for s in seeds]
    ).reshape(len(seeds), -1)
    return seeds, diff


def paired_difference_caption(methods: list[MethodRuns], reference: MethodRuns) -> str:
    """The one sentence saying what :func:`plot_paired_differences` shows."""
    name = DOMAIN_TITLES.get(reference.domain, reference.domain)
    return (
        f"{name}: each method's cumulative reward minus {display_name(reference)}'s on the "
        "same seeds (mean and 95% confidence band over the paired runs); above zero, the "
        f"method had accrued more reward than {display_name(reference)} by that episode."
    )


def plot_paired_differences(methods: list[MethodRuns], reference: MethodRuns, path: Path) -> Path:
    """Each method minus ``reference``, paired by seed, against episodes.

    One panel per method, each with its own vertical scale and a zero line, so that a
    difference of a few reward per episode is as visible beside one of a hundred.
    Methods with no seed in common with ``reference`` are left out; each panel gives
    its number of pairs. The title is :func:`paired_difference_caption`.

    Args:
        methods: one domain's methods; ``reference`` among them is skipped.
        reference: the method subtracted.
        path: the PNG file to write.

    Returns:
        ``path``.
    """
    import math
    import textwrap

    plt = _pyplot()
    pairs = [(m, paired_differences(m, reference)) for m in methods if m is not reference]
    pairs = [(m, d) for m, (seeds, d) in pairs if seeds]
    cols = 1 if len(pairs) < 2 else 2
    rows = max(1, math.ceil(len(pairs) / cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(7.5, 1.2 + 2.1 * rows), dpi=110, squeeze=False, sharex=True
    )
    for ax in axes.flat[len(pairs) :]:
        ax.set_visible(False)
    x = reference.cumulative_x
    for ax, (method, diff) in zip(axes.flat, pairs, strict=False):
        ci = mean_ci(diff)
        ax.axhline(0.0, color="black", lw=0.8)
        (line,) = ax.plot(x, ci.mean, lw=1.2)
        if ci.n > 1:
            ax.fill_between(x, ci.low, ci.high, color=line.get_color(), alpha=0.25, lw=0)
        ax.set_title(f"{display_name(method)} (n={ci.n} pairs)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="both", style="sci", scilimits=(-3, 4))
    for ax in axes[-1]:
        ax.set_xlabel("episodes", fontsize=8)
    fig.supylabel(f"cumulative reward minus {display_name(reference)}'s", fontsize=8)
    caption = paired_difference_caption(methods, reference)
    fig.suptitle("\n".join(textwrap.wrap(caption, 95)), fontsize=8)
    return _save(fig, path)


def _save(fig: Any, path: Path) -> Path:
    """Lay ``fig`` out, write it to ``path`` (making its folder) and close it."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    _pyplot().close(fig)
    return path
