"""The paper's Figures 4 and 5, per domain, as PNG files (matplotlib, ``plots`` extra).

Figure 4 plots the uniform moving average of the reward per episode over the last
1,000 episodes, Figure 5 the cumulative reward; one line per method, with a shaded
95% confidence band over runs (Student's t), as the paper's error bars.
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
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
