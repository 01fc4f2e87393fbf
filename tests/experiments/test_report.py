"""The report: tables, t-tests and the paper's claims judged on known data."""

import csv

import numpy as np
import pytest
from scipy import stats

from evalloc.experiments.aggregate import collect
from evalloc.experiments.config import RunConfig
from evalloc.experiments.execute import RunResult
from evalloc.experiments.report import check_claims, fmt_p, write_report
from evalloc.experiments.storage import RUNS_CSV_COLUMNS, find_runs, write_run
from evalloc.paper import settings

EPISODES = 3000  # 3 generations of 1,000: the moving average has 2,001 points


def write_method(results, domain, allocator, level, spread, champion, seeds=5, noise_seed=None):
    """Runs whose returns are ``level + spread * noise`` (known means per run)."""
    for seed in range(seeds):
        config = RunConfig(
            domain=domain,
            searcher="neat",
            allocator=allocator,
            seed=seed,
            population=10,
            generations=3,
            episodes_per_generation=1000,
            champion_episodes=50,
            allocator_params=settings(allocator, domain),
        )
        rng = np.random.default_rng([seed, len(allocator) if noise_seed is None else noise_seed])
        returns = level + spread * rng.standard_normal(EPISODES)
        result = RunResult(
            config=config,
            returns=returns,
            choices=np.zeros(EPISODES, dtype=np.int32),
            champion_returns=champion + rng.standard_normal(50),
            generations=[{"generation": g} for g in range(3)],
            champion=None,
            wall_seconds=1.0,
        )
        write_run(result, results / config.folder_name)


@pytest.fixture
def paper_like(tmp_path):
    """Measurements shaped like the paper's findings in both domains."""
    for allocator, level in (("uniform", -400), ("egreedy", -200), ("softmax", -110), ("ie", -110)):
        write_method(tmp_path, "mountain-car", allocator, level, 30.0, -52.0)
    for allocator, level, champion in (
        ("uniform", -9000, -10_100.0),
        ("egreedy", -8000, -11_100.0),
        ("softmax", -7000, -10_100.0),
        ("ie", -7001, -10_100.0),
    ):
        write_method(tmp_path, "scheduling", allocator, level, 300.0, champion)
    return tmp_path


def test_collect_groups_runs_into_methods_with_curves(paper_like):
    runs, rejected = find_runs(paper_like)
    methods = collect(runs, points=100)
    assert list(methods) == ["mountain-car", "scheduling"] and rejected == []
    labels = [m.label for m in methods["mountain-car"]]
    assert labels == ["uniform", "egreedy", "softmax", "ie"]
    m = methods["mountain-car"][0]
    assert m.n_runs == 5 and m.moving.shape == (5, 100) and m.cumulative.shape == (5, 100)
    assert m.moving_x[0] == 1000 and m.moving_x[-1] == EPISODES
    assert m.cumulative_x[-1] == EPISODES
    first = next(r for r in runs if r.config == m.configs[0])
    returns = first.returns()
    assert m.cumulative[0, -1] == pytest.approx(returns.sum())
    assert m.moving[0, 0] == pytest.approx(returns[:1000].mean())
    assert m.online[0] == pytest.approx(returns.mean())


def test_claims_hold_on_paper_like_data(paper_like):
    claims = check_claims(collect(find_runs(paper_like)[0], points=10))
    # Every claim held, but scheduling's absolute champion scores, which this
    # reconstruction cannot test (another scale than the paper's simulator).
    judged = [c for c in claims if not (c.domain == "scheduling" and "-10,100" in c.text)]
    assert len(judged) == len(claims) - 1
    assert judged and all(c.status == "held" for c in judged), [
        (c.text, c.evidence) for c in judged if c.status != "held"
    ]


def test_claims_that_fail_are_said_plainly(tmp_path):
    # egreedy best on-line, champions far from the paper's.
    for allocator, level in (("uniform", -400), ("egreedy", -100), ("softmax", -300), ("ie", -150)):
        write_method(tmp_path, "mountain-car", allocator, level, 30.0, -80.0)
    claims = {c.text: c for c in check_claims(collect(find_runs(tmp_path)[0], points=10))}
    beat = claims["Softmax and interval estimation accrue more reward than ε-greedy (Figs. 4, 5)"]
    assert beat.status == "did not hold"
    alike = claims["Softmax and interval estimation do not differ significantly on-line"]
    assert alike.status == "did not hold"
    assert (
        claims["The final champions of all four methods score about -52"].status == "did not hold"
    )
    assert (
        claims[
            "All three on-line methods (ε-greedy, softmax, interval estimation) accrue more "
            "reward per episode than uniform allocation (off-line NEAT) (Figs. 4, 5)"
        ].status
        == "held"
    )


def test_missing_methods_are_not_tested(tmp_path):
    # The same noise for both: their runs are equal, so "alike" must hold.
    write_method(tmp_path, "mountain-car", "softmax", -100, 10.0, -52.0, noise_seed=0)
    write_method(tmp_path, "mountain-car", "ie", -100, 10.0, -52.0, noise_seed=0)
    claims = {c.text: c for c in check_claims(collect(find_runs(tmp_path)[0], points=10))}
    alike = claims["Softmax and interval estimation do not differ significantly on-line"]
    assert alike.status == "held", alike.evidence
    above = claims[
        "All three on-line methods (ε-greedy, softmax, interval estimation) accrue more "
        "reward per episode than uniform allocation (off-line NEAT) (Figs. 4, 5)"
    ]
    assert (above.status, above.evidence) == ("not tested", "no runs of uniform, egreedy")


def test_write_report_puts_numbers_beside_the_papers(paper_like, tmp_path_factory):
    report = write_report(paper_like)
    text = report.path.read_text()
    assert report.path == paper_like / "report" / "report.md"
    # Figures 4 and 5 and the paired differences, per domain.
    assert len(report.figures) == 6 and all(f.stat().st_size > 1000 for f in report.figures)
    for figure in report.figures:
        assert f"figures/{figure.name}" in text
    assert "≈ -52" in text and "≈ -10,100" in text and "≈ -11,100" in text
    assert "Pairwise t-tests" in text and "**held**" in text
    # The t-test p-value in the table is scipy's, formatted as the report formats it.
    methods = report.methods["scheduling"]
    p = stats.ttest_ind(methods[0].online, methods[1].online).pvalue
    rows = [line for line in text.splitlines() if line.startswith("| uniform | egreedy |")]
    assert len(rows) == 4  # on-line and champion tables of both domains
    scheduling_online = rows[2].split(" | ")
    assert scheduling_online[6] == fmt_p(p)
    with open(paper_like / "report" / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 40 and tuple(rows[0]) == RUNS_CSV_COLUMNS
    first = rows[0]
    assert (first["generations"], first["episodes_per_generation"], first["seed"]) == (
        "3",
        "1000",
        "0",
    )
    assert first["code_commit"] and first["allocator_params"].startswith("{")
    # A second report of the same folder ignores the first one's files.
    again = write_report(paper_like)
    assert again.path.read_text() == text


def test_the_report_names_its_results_folder_without_this_machines_paths(paper_like, monkeypatch):
    monkeypatch.chdir(paper_like.parent)
    text = write_report(paper_like).path.read_text()
    assert f"Results: `{paper_like.name}`," in text
    assert str(paper_like.parent) not in text
    monkeypatch.chdir(paper_like)  # the report is written from inside the results
    assert "Results: `.`," in write_report(paper_like).path.read_text()


def test_allocators_beyond_the_paper_get_figures_of_their_own(paper_like):
    write_method(paper_like, "mountain-car", "thompson", -100, 30.0, -52.0)
    report = write_report(paper_like)
    names = sorted(f.name for f in report.figures)
    assert "fig4-moving-average-mountain-car-beyond-the-paper.png" in names
    assert "fig5-cumulative-reward-mountain-car-beyond-the-paper.png" in names
    assert len(names) == 9  # scheduling has only the paper's allocators
    assert "paired-difference-mountain-car-beyond-the-paper.png" in names
    # The report keeps its own title (a loop variable once replaced it with the last
    # beyond-the-paper figure's) and names those figures in words.
    text = report.path.read_text()
    assert text.startswith("# evalloc report") and "beyond the paper (Figure" not in text
    assert "![Mountain car, beyond the paper](figures/fig4-moving-average-mountain-car-" in text
    claims = [c for c in report.claims if c.domain == "mountain-car"]
    assert claims and all(c.status == "held" for c in claims)  # thompson is not one of them


def test_damaged_runs_are_left_out_and_listed(paper_like):
    victim = sorted(p for p in paper_like.iterdir() if p.is_dir())[0]
    (victim / "returns.npy").write_bytes(b"\x93NUMPY")
    report = write_report(paper_like)
    assert [folder for folder, _ in report.rejected] == [victim]
    assert "Run folders left out" in report.path.read_text()


def test_report_of_an_empty_or_missing_folder_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="no finished runs"):
        write_report(tmp_path)
    with pytest.raises(ValueError, match="not a folder"):
        write_report(tmp_path / "nowhere")


def test_labels_show_only_the_parameters_that_tell_methods_apart():
    from evalloc.experiments.aggregate import _labels

    sizes = (100, 100, 10_000)
    keys = [
        ("neat", (), "ie", (("alpha", 20.0),), *sizes),
        ("neat", (), "ie", (("alpha", 20), ("std_estimate", "pooled")), *sizes),
        ("neat", (), "softmax", (("tau", 50.0),), *sizes),
        ("neat", (), "softmax", (("tau", 5.0),), *sizes),
    ]
    assert _labels(keys) == [
        "ie",
        "ie(std_estimate=pooled)",
        "softmax(tau=50.0)",
        "softmax(tau=5.0)",
    ]


def test_scheduling_champion_scores_are_not_tested_against_the_papers_scale(paper_like):
    report = write_report(paper_like)
    [absolute] = [c for c in report.claims if c.domain == "scheduling" and "-10,100" in c.text]
    assert absolute.status == "not tested"
    assert "never published" in absolute.evidence and "measured:" in absolute.evidence
    # Mountain car's absolute champion claim is still judged.
    [car] = [c for c in report.claims if c.domain == "mountain-car" and "-52" in c.text]
    assert car.status in ("held", "did not hold")


def test_paired_differences_subtract_the_reference_run_of_the_same_seed(paper_like):
    from evalloc.experiments.plots import paired_difference_caption, paired_differences

    write_method(paper_like, "mountain-car", "thompson", -100, 30.0, -52.0, seeds=3)
    report = write_report(paper_like)
    methods = {m.label: m for m in report.methods["mountain-car"]}
    ie, thompson = methods["ie"], methods["thompson"]
    seeds, diff = paired_differences(thompson, ie)
    assert seeds == [0, 1, 2] and diff.shape == (3, ie.cumulative_x.shape[0])
    for k, seed in enumerate(seeds):
        np.testing.assert_array_equal(diff[k], thompson.cumulative[k] - ie.cumulative[seed])
    # Known levels: thompson -100 and ie -110 per episode, so 10 more per episode.
    assert diff[:, -1].mean() / EPISODES == pytest.approx(10.0, abs=2.0)
    text = report.path.read_text()
    caption = paired_difference_caption(report.methods["mountain-car"], ie)
    assert caption in text and caption.startswith("Mountain car: each method's cumulative")
    assert "as the paper's Figure 4." in text and "as the paper's Figure 5;" in text
    assert f'`evalloc.experiments.load_results("{paper_like.name}")`' in text
