"""Every refusal comes before the first episode, in one line, never a traceback: every
folder a command will write, every key of a spec, every number and nesting."""

import json
from pathlib import Path

import pytest
from reliability_helpers import GRID, RUN, TINY, assert_one_line_error, cli, snapshot

from evalloc.runtime.workers import MAX_WORKERS

pytest.importorskip("matplotlib")


def user_file_in_report(report: Path) -> str:
    report.mkdir(parents=True)
    (report / "notes.md").write_text("mine")
    return "notes.md"


def user_report_md(report: Path) -> str:
    report.mkdir(parents=True)
    (report / "report.md").write_text("# mine")
    return "report.md"


def report_is_a_file(report: Path) -> str:
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text("mine")
    return "is a file"


def report_is_a_link(report: Path) -> str:
    report.parent.mkdir(parents=True, exist_ok=True)
    (report.parent.parent / "elsewhere").mkdir()
    report.symlink_to(report.parent.parent / "elsewhere")
    return "symbolic link"


def figures_is_a_file(report: Path) -> str:
    report.mkdir(parents=True)
    (report / ".evalloc-report").write_text('{"format": "evalloc-report/1"}')
    (report / "figures").write_text("mine")
    return "figures"


def runs_csv_header_without_marker(report: Path) -> str:
    from evalloc.experiments.storage import RUNS_CSV_COLUMNS

    report.mkdir(parents=True)
    (report / "runs.csv").write_text(",".join(RUNS_CSV_COLUMNS) + "\n")
    return ".evalloc-report"


REPORT_FOLDERS = [
    user_file_in_report,
    user_report_md,
    report_is_a_file,
    report_is_a_link,
    figures_is_a_file,
    runs_csv_header_without_marker,
]


@pytest.mark.parametrize("make", REPORT_FOLDERS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("command", ["grid --report", "reproduce"])
def test_the_report_folder_is_checked_before_the_first_run(
    tmp_path, capsys, monkeypatch, make, command
):
    import evalloc.experiments.runner as runner

    def no_runs(*args, **kwargs):
        raise AssertionError("a run started before the refusal")

    monkeypatch.setattr(runner, "validate_configs", no_runs)
    results = tmp_path / "RESULTS"
    offender = make(results / "report")
    if command == "grid --report":
        args = [*GRID, "--report", "--out", results]
    else:
        args = ["reproduce", "--out", results, "--runs", "1", *TINY, "--backend", "serial"]
        args += ["--no-progress"]
    before = snapshot(tmp_path)
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, offender)
    assert snapshot(tmp_path) == before


SPEC = {
    "domains": ["mountain-car"],
    "searchers": ["neat"],
    "allocators": ["uniform"],
    "seeds": 1,
    "population": 6,
    "generations": 2,
    "episodes_per_generation": 30,
    "champion_episodes": 5,
}


def spec_with(**changes) -> dict:
    return {**SPEC, **changes}


UNKNOWN_KEYS = [
    ("top level", spec_with(seed=3), "seed", "allowed"),
    ("component", spec_with(allocators=[{"name": "softmax", "parms": {}}]), "parms", "allowed"),
    (
        "allocator domain_params domain",
        spec_with(allocators=[{"name": "softmax", "domain_params": {"moutain-car": {"tau": 5}}}]),
        "moutain-car",
        "mountain-car",
    ),
    (
        "searcher domain_params domain",
        spec_with(searchers=[{"name": "neat", "domain_params": {"scheduling": {}}}]),
        "scheduling",
        "mountain-car",
    ),
    (
        "domain_params of a second domain only",
        spec_with(
            domains=["mountain-car", "scheduling"],
            allocators=[{"name": "ie", "domain_params": {"Scheduling": {"alpha": 5}}}],
        ),
        "Scheduling",
        "scheduling",
    ),
    (
        "allocator parameter",
        spec_with(allocators=[{"name": "softmax", "params": {"taux": 5}}]),
        "taux",
        "tau",
    ),
    (
        "allocator parameter in domain_params",
        spec_with(allocators=[{"name": "ie", "domain_params": {"mountain-car": {"alfa": 5}}}]),
        "alfa",
        "alpha",
    ),
    (
        "searcher parameter",
        spec_with(searchers=[{"name": "neat", "params": {"weight_power": 1}}]),
        "weight_power",
        "allowed",
    ),
    (
        "prior parameter",
        spec_with(prior="lineage", prior_params={"herit": 0.3}),
        "herit",
        "allowed",
    ),
]


@pytest.mark.parametrize(
    "spec, key, allowed", [c[1:] for c in UNKNOWN_KEYS], ids=[c[0] for c in UNKNOWN_KEYS]
)
def test_an_unknown_key_anywhere_in_a_spec_is_one_line_naming_it(
    tmp_path, capsys, spec, key, allowed
):
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec))
    args = ["grid", "--spec", path, "--out", tmp_path / "out", "--backend", "serial"]
    status, _, err = cli([*args, "--no-progress"], capsys)
    assert_one_line_error(status, err, key, allowed)
    assert not (tmp_path / "out").exists()


HUGE = str(10**30)


@pytest.mark.parametrize(
    "args",
    [
        ["grid", "--domain", "mountain-car", "--allocator", "uniform", "--seeds", HUGE, *TINY],
        ["grid", "--domain", "mountain-car", "--allocator", "uniform", "--seeds", "2000000"],
        ["reproduce", "--runs", HUGE, "--backend", "serial"],
    ],
    ids=["grid --seeds 10**30", "grid --seeds 2e6", "reproduce --runs 10**30"],
)
def test_too_many_seeds_is_one_line(tmp_path, capsys, args):
    status, _, err = cli([*args, "--out", tmp_path / "out"], capsys)
    assert_one_line_error(status, err, "seeds")
    assert not (tmp_path / "out").exists()


def nested(depth: int) -> str:
    return "[" * depth + "]" * depth


@pytest.mark.parametrize("depth", [1_000, 100_000])
@pytest.mark.parametrize("where", ["top-level key", "allocators", "allocator params"])
def test_a_spec_nested_deeply_is_one_line(tmp_path, capsys, depth, where):
    inner = nested(depth)
    text = {
        "top-level key": json.dumps(SPEC)[:-1] + f', "x": {inner}}}',
        "allocators": json.dumps(spec_with(allocators="@")).replace('"@"', f'["uniform", {inner}]'),
        "allocator params": json.dumps(
            spec_with(allocators=[{"name": "uniform", "params": "@"}])
        ).replace('"@"', '{"a": ' + inner + "}"),
    }[where]
    path = tmp_path / "spec.json"
    path.write_text(text)
    status, _, err = cli(["grid", "--spec", path, "--out", tmp_path / "out"], capsys)
    assert status == 2 and "Traceback" not in err, err
    assert len([line for line in err.splitlines() if "error:" in line]) == 1, err
    assert len(err) < 2000, err  # the value is abbreviated, not echoed 100,000 levels deep
    assert not (tmp_path / "out").exists()


# One past each pool's own limit (a count within Ray's limit would really start that
# many actors), and far past it; a pool that started anyway would fail the test.
@pytest.mark.parametrize(
    ("pool", "workers"),
    [(p, str(n)) for p in ("threads", "processes", "ray") for n in (MAX_WORKERS[p] + 1, 100_000)],
)
def test_episode_workers_beyond_the_pools_limit_are_refused_up_front(
    tmp_path, capsys, monkeypatch, pool, workers
):
    from evalloc.runtime import workers as workers_module

    def no_pool(*args, **kwargs):
        raise AssertionError("a pool started before the refusal")

    monkeypatch.setitem(workers_module._POOL_KINDS, pool, no_pool)
    args = [*RUN, "--episode-workers", workers, "--episode-pool", pool, "--out", tmp_path / "o"]
    status, _, err = cli(args, capsys)
    assert_one_line_error(status, err, "--episode-workers", "at most")
    assert not (tmp_path / "o").exists()


def test_the_worker_pool_itself_bounds_its_workers():
    from evalloc.domains import get_domain
    from evalloc.runtime import WorkerPool

    for kind in ("threads", "processes", "ray"):
        with pytest.raises(ValueError, match=f"at most {MAX_WORKERS[kind]:,}"):
            WorkerPool(get_domain("mountain-car"), 100_000, kind)


@pytest.mark.parametrize(
    "args",
    [
        [*RUN, "--out", ""],
        [*GRID, "--out", ""],
        ["report", ""],
        ["report", ".", "--out", ""],
        ["reproduce", "--out", ""],
        ["grid", "--spec", "", "--out", "x"],
    ],
    ids=["run --out", "grid --out", "report RESULTS", "report --out", "reproduce --out", "spec"],
)
def test_an_empty_path_is_refused(tmp_path, capsys, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    status, _, err = cli(args, capsys)
    assert status == 2 and "empty path" in err, err
    assert list(tmp_path.iterdir()) == []


def test_the_memory_hint_names_the_cause(tmp_path, capsys, monkeypatch):
    import evalloc.experiments.runner as runner

    def no_memory(configs):
        raise MemoryError()

    monkeypatch.setattr(runner, "validate_configs", no_memory)
    base = ["grid", "--domain", "mountain-car", "--allocator", "uniform", *TINY]
    status, _, err = cli([*base, "--seeds", "20000", "--out", tmp_path / "g"], capsys)
    assert_one_line_error(status, err, "out of memory", "--seeds")
    assert "--population" not in err
    status, _, err = cli([*base, "--seeds", "2", "--out", tmp_path / "g"], capsys)
    assert_one_line_error(status, err, "out of memory", "--population")
