"""The evalloc command: run, grid, report, reproduce; errors exit 2 without a traceback."""

import argparse
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

from evalloc.cli import build_parser, main

TINY = ["--population", "8", "--generations", "2", "--episodes-per-generation", "40"]
TINY += ["--champion-episodes", "10"]


def test_reproduce_on_a_tiny_grid_writes_figures_and_report(tmp_path, capsys):
    out = tmp_path / "repro"
    status = main(
        [
            "reproduce",
            "--runs",
            "2",
            *TINY,
            "--out",
            str(out),
            "--backend",
            "serial",
            "--no-progress",
        ]
    )
    assert status == 0
    report = out / "report" / "report.md"
    text = report.read_text()
    for domain in ("mountain-car", "scheduling"):
        for figure in (f"fig4-moving-average-{domain}.png", f"fig5-cumulative-reward-{domain}.png"):
            assert (out / "report" / "figures" / figure).stat().st_size > 1000
            assert f"figures/{figure}" in text
    assert "The paper's claims" in text and "Pairwise t-tests" in text
    captured = capsys.readouterr()
    printed = captured.out
    assert "(16 runs executed, 0 already finished)" in captured.err
    assert "on-line reward/episode" in printed and "softmax" in printed  # the summary table
    assert "evalloc reproduce:" in printed
    # Again: nothing is rerun, the same report comes out.
    assert (
        main(
            [
                "reproduce",
                "--runs",
                "2",
                *TINY,
                "--out",
                str(out),
                "--backend",
                "serial",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "(0 runs executed, 16 already finished)" in capsys.readouterr().err
    assert report.read_text() == text


def test_run_writes_summary_json_and_reuses_a_finished_run(tmp_path, capsys):
    out = tmp_path / "one"
    args = [
        "run",
        "--domain",
        "scheduling",
        "--allocator",
        "softmax",
        "--param",
        "tau=300",
        *TINY,
        "--seed",
        "4",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("online_mean_return", "champion_mean_return", "episodes", "wall_seconds"):
        assert key in summary
    assert summary["episodes"] == 80
    config = json.loads((out / "config.json").read_text())
    assert config["allocator_params"] == {"tau": 300} and config["seed"] == 4
    for name in ("returns.npy", "choices.npy", "champion_returns.npy", "generations.csv"):
        assert (out / name).is_file()
    printed = json.loads(capsys.readouterr().out)
    assert printed["online_mean_return"] == summary["online_mean_return"]
    assert main(args) == 0
    assert "already holds this finished run" in capsys.readouterr().err
    # Another configuration into the same folder needs --force.
    other = [a if a != "4" else "5" for a in args]
    assert main(other) == 2
    assert "--force" in capsys.readouterr().err
    assert main([*other, "--force"]) == 0
    assert json.loads((out / "config.json").read_text())["seed"] == 5


def test_grid_from_flags_and_report(tmp_path, capsys):
    out = tmp_path / "grid"
    args = [
        "grid",
        "--domain",
        "mountain-car",
        "--allocator",
        "uniform",
        "ie",
        "--seeds",
        "2",
        *TINY,
        "--param",
        "ie.alpha=10",
        "--out",
        str(out),
        "--backend",
        "serial",
        "--no-progress",
        "--report",
    ]
    assert main(args) == 0
    configs = [json.loads(p.read_text()) for p in out.glob("*/config.json")]
    assert len(configs) == 4
    assert {json.dumps(c["allocator_params"]) for c in configs} == {"{}", '{"alpha": 10}'}
    assert (out / "report" / "report.md").is_file()
    assert main(["report", str(out), "--out", str(tmp_path / "elsewhere")]) == 0
    assert (tmp_path / "elsewhere" / "report.md").is_file()


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "evalloc.cli", *args], capture_output=True, text=True, timeout=300
    )


def status_of(args, capsys):
    """main()'s exit status, whether returned or raised by argparse, and its stderr."""
    try:
        status = main(args)
    except SystemExit as exit_info:
        status = exit_info.code
    return status, capsys.readouterr().err


def invalid_cases(tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("not a folder")
    x, g = str(tmp_path / "x"), str(tmp_path / "g")
    return [
        (
            ["run", "--domain", "mountain-car", "--allocator", "nope", "--out", x],
            "unknown allocator",
        ),
        (["run", "--domain", "moon", "--allocator", "uniform", "--out", x], "unknown domain"),
        (
            [
                "run",
                "--domain",
                "mountain-car",
                "--allocator",
                "uniform",
                "--generations",
                "-3",
                "--out",
                x,
            ],
            "must be >= 1",
        ),
        (
            [
                "run",
                "--domain",
                "mountain-car",
                "--allocator",
                "uniform",
                "--seed",
                "-1",
                "--out",
                x,
            ],
            "must be >= 0",
        ),
        (
            [
                "run",
                "--domain",
                "mountain-car",
                "--allocator",
                "softmax",
                "--param",
                "temp=3",
                "--out",
                x,
            ],
            "temp",
        ),
        (
            [
                "run",
                "--domain",
                "mountain-car",
                "--allocator",
                "uniform",
                "--searcher",
                "gp",
                "--out",
                x,
            ],
            "unknown searcher",
        ),
        (
            ["run", "--domain", "mountain-car", "--allocator", "uniform", "--out", str(a_file)],
            "is a file",
        ),
        (["grid", "--domain", "mountain-car", "--seeds", "-1", "--out", g], "must be >= 1"),
        (["grid", "--allocator", "uniform", "greedy", "--out", g], "unknown allocator"),
        (["grid", "--allocator", "uniform", "--out", str(a_file)], "is a file"),
        (["grid", "--spec", str(tmp_path / "no.json"), "--out", g], "cannot read --spec"),
        (["reproduce", "--out", str(a_file), "--runs", "1", *TINY], "is a file"),
        (["reproduce", "--episodes-per-generation", "0"], "must be >= 1"),
        (["reproduce", "--workers", "-2"], "must be >= 1"),
        (["report", str(tmp_path / "missing")], "not a folder"),
        (["frobnicate"], "invalid choice"),
    ]


def test_invalid_arguments_exit_2_with_a_message_and_no_traceback(tmp_path, capsys):
    for args, message in invalid_cases(tmp_path):
        status, err = status_of(args, capsys)
        assert status == 2, (args, err)
        assert message in err, (args, err)
        assert "Traceback" not in err, (args, err)
    assert not (tmp_path / "x").exists() and not (tmp_path / "g").exists()


def test_the_console_entry_point_exits_2_without_a_traceback(tmp_path):
    cases = invalid_cases(tmp_path)
    for args, message in (cases[0], cases[2], cases[9]):
        result = run_cli(*args)
        assert result.returncode == 2, (args, result.stderr)
        assert message in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_the_console_script_and_python_m_run_the_one_main(tmp_path):
    # evalloc.cli is a package (parser, configs, commands, shell): the console script
    # named in pyproject.toml and `python -m evalloc.cli` both reach shell.main.
    import evalloc.cli.shell as shell

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    script = tomllib.loads(pyproject.read_text())["project"]["scripts"]["evalloc"]
    module, _, name = script.partition(":")
    assert getattr(importlib.import_module(module), name) is shell.main is main
    result = run_cli("--version")
    assert result.returncode == 0 and result.stdout.startswith("evalloc "), result.stderr


def test_every_option_is_explained_in_help():
    parser = build_parser()
    subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(subparsers.choices) == {"run", "grid", "report", "reproduce", "warm-up"}
    for name, sub in subparsers.choices.items():
        assert sub.description, name
        for action in sub._actions:
            assert action.help, (name, action.dest)
        assert "--help" in sub.format_help()
    for option in ("--full", "--backend", "--workers", "--ray-address", "--runs"):
        assert option in subparsers.choices["reproduce"].format_help()


def test_a_stop_that_numba_wrapped_in_a_system_error_is_a_clean_stop(monkeypatch, capsys):
    # Ctrl-C raised while compiled code called back into Python surfaces as a SystemError
    # chained to the KeyboardInterrupt: the command still stops as Ctrl-C stops it.
    import evalloc.cli as cli

    def interrupted(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as err:
            raise SystemError("returned a result with an exception set") from err

    def broken(args):
        raise SystemError("an internal error, not a stop")

    monkeypatch.setitem(cli.COMMANDS, "warm-up", interrupted)
    assert main(["warm-up"]) == 130
    assert "evalloc: interrupted; finished runs are saved" in capsys.readouterr().err
    monkeypatch.setitem(cli.COMMANDS, "warm-up", broken)
    with pytest.raises(SystemError, match="internal error"):
        main(["warm-up"])


def test_a_lost_episode_worker_is_one_line_not_a_traceback(monkeypatch, capsys):
    import evalloc.cli as cli
    from evalloc.experiments.backends import RunFailedError
    from evalloc.runtime.workers import EpisodeWorkerLost

    def lost(args):
        cause = EpisodeWorkerLost("episode worker process 1 of 2 died (killed by SIGKILL)")
        raise RunFailedError(f"run r failed: {cause}") from cause

    monkeypatch.setitem(cli.COMMANDS, "warm-up", lost)
    assert main(["warm-up"]) == 1
    err = capsys.readouterr().err
    assert "died (killed by SIGKILL)" in err and "Traceback" not in err
