"""Statistics that are undefined (one run per method, no champion episodes, no
variation, df <= 0) make a claim "not tested (why)", never held or not held."""

import numpy as np
import pytest
from reliability_helpers import cli

from evalloc.experiments.aggregate import collect
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult
from evalloc.experiments.report import check_claims, ttest_table
from evalloc.experiments.statistics import ttest
from evalloc.experiments.storage import find_runs, write_run
from evalloc.paper import recorded_settings

ALLOCATORS = ("uniform", "egreedy", "softmax", "ie")


def write_runs(results, seeds, champion_episodes=20, spread=10.0, levels=None):
    """Mountain-car runs of the paper's four allocators with known on-line levels."""
    levels = levels or {"uniform": -300.0, "egreedy": -200.0, "softmax": -100.0, "ie": -150.0}
    for allocator in ALLOCATORS:
        for seed in range(seeds):
            config = RunConfig(
                domain="mountain-car",
                searcher="neat",
                allocator=allocator,
                seed=seed,
                population=4,
                generations=1,
                episodes_per_generation=50,
                champion_episodes=champion_episodes,
                allocator_params=recorded_settings(allocator, "mountain-car"),
            )
            rng = np.random.default_rng([seed, len(allocator)])
            returns = levels[allocator] + spread * rng.standard_normal(50)
            result = RunResult(
                config=config,
                returns=returns,
                choices=np.zeros(50, dtype=np.int32),
                champion_returns=-52.0 + spread * rng.standard_normal(champion_episodes),
                generations=[{"generation": 0}],
                champion=None,
                wall_seconds=0.1,
            )
            write_run(result, results / config.folder_name)


def claims_of(results):
    return check_claims(collect(find_runs(results)[0], points=10))


def claims_on_t_tests(claims):
    """The claims that rest on t-tests (all but "champions score about ..." against the
    paper's numbers, a comparison of means that one run still allows)."""
    return [c for c in claims if "score about" not in c.text]


def test_one_run_per_method_tests_nothing(tmp_path, capsys):
    write_runs(tmp_path, seeds=1)
    claims = claims_on_t_tests(claims_of(tmp_path))
    assert claims and all(c.status == "not tested" for c in claims), claims
    ie_as_much = next(c for c in claims if c.text.startswith("Interval estimation earns"))
    assert "needs at least 2 runs" in ie_as_much.evidence  # IE is lower: never "held"
    status, out, _ = cli(["report", tmp_path], capsys)
    assert status == 0
    judged = [line for line in out.splitlines() if line.startswith(("[held]", "[did not"))]
    assert all("score about" in line for line in judged), judged
    assert "[not tested (on-line reward" in out
    text = (tmp_path / "report" / "report.md").read_text()
    rows = [line for line in text.splitlines() if "**held**" in line or "**did not" in line]
    assert all("score about" in row for row in rows), rows
    assert "| -2 |" not in text and "| 0 |" not in text.split("Pairwise")[1]  # no df <= 0


def test_no_champion_episodes_leaves_the_champion_claims_untested(tmp_path, capsys):
    write_runs(tmp_path, seeds=3, champion_episodes=0)
    claims = {c.text: c for c in claims_of(tmp_path)}
    champion = [c for t, c in claims.items() if "champion" in t.lower()]
    assert champion and all(c.status == "not tested" for c in champion)
    assert all("no final champion scores" in c.evidence for c in champion)
    online = claims["Softmax and interval estimation accrue more reward than ε-greedy (Figs. 4, 5)"]
    assert online.status in ("held", "did not hold")  # on-line claims are still tested
    status, out, _ = cli(["report", tmp_path], capsys)
    assert status == 0 and "[not tested (no final champion scores" in out


def test_no_variation_is_not_evidence(tmp_path):
    write_runs(tmp_path, seeds=3, spread=0.0, levels=dict.fromkeys(ALLOCATORS, -2500.0))
    claims = claims_on_t_tests(claims_of(tmp_path))
    assert all(c.status == "not tested" for c in claims), [(c.text, c.status) for c in claims]
    assert any("no variation" in c.evidence for c in claims)


@pytest.mark.parametrize(
    "x, y, why",
    [
        ([1.0], [2.0], "needs at least 2 runs"),
        ([], [1.0, 2.0], "0 runs of a"),
        ([], [], "0 runs of a and 0 runs of b"),
        ([3.0, 3.0], [3.0, 3.0], "no variation"),
        ([3.0, 3.0], [4.0, 4.0], "no variation"),
        ([np.inf, 1.0], [1.0, 2.0], "non-finite"),
    ],
)
def test_undefined_t_tests_say_why_in_the_table(x, y, why):
    t = ttest("a", x, "b", y)
    assert not t.defined and why in t.undefined and not t.significant()
    row = ttest_table([t]).splitlines()[-1]
    assert f"not tested ({t.undefined})" in row and "| yes |" not in row and "| no |" not in row
