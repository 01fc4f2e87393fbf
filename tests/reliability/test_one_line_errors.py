"""Conditions of the machine end in one line and exit status 2, never a traceback."""

import errno
import os
import socket
import sys
import threading

import pytest
from reliability_helpers import (
    GRID,
    RUN,
    assert_one_line_error,
    cli,
    run_cli_process,
    without_module,
)

import evalloc.experiments.storage.crash_safe as crash_safe
import evalloc.experiments.storage.writing as writing


@pytest.mark.parametrize(
    "code", [errno.ENOSPC, errno.EROFS, errno.EBUSY, errno.ENOTDIR, errno.EIO, errno.EDQUOT]
)
@pytest.mark.parametrize("command", ["run", "grid"])
def test_a_file_system_error_while_writing_is_one_line(
    tmp_path, capsys, monkeypatch, code, command
):
    def fail(path, data):
        raise OSError(code, os.strerror(code), str(path))

    for module in (crash_safe, writing):  # grid.json's writer and the run's
        monkeypatch.setattr(module, "write_synced", fail)
    args = [*RUN] if command == "run" else [*GRID]
    status, _, err = cli([*args, "--out", tmp_path / "out"], capsys)
    assert_one_line_error(status, err, os.strerror(code), str(tmp_path / "out"))
    # Nothing half-written is left behind: no temporary folder, no summary.
    assert not list(tmp_path.rglob(".tmp-*")) and not list(tmp_path.rglob("summary.json"))


def test_out_of_memory_in_a_run_is_one_line(tmp_path, capsys, monkeypatch):
    import evalloc.experiments.backends as backends

    def no_memory(*args, **kwargs):
        raise MemoryError()

    monkeypatch.setattr(backends, "execute_run", no_memory)
    for args in ([*RUN, "--out", tmp_path / "r"], [*GRID, "--out", tmp_path / "g"]):
        status, _, err = cli(args, capsys)
        assert_one_line_error(status, err, "out of memory")


def test_out_of_memory_outside_a_run_is_one_line(tmp_path, capsys, monkeypatch):
    import evalloc.experiments.runner as runner

    def no_memory(configs):
        raise MemoryError()

    monkeypatch.setattr(runner, "validate_configs", no_memory)
    status, _, err = cli([*GRID, "--out", tmp_path / "g"], capsys)
    assert_one_line_error(status, err, "out of memory", "--population")


@pytest.mark.parametrize(
    "blocked, args, extra",
    [
        ("torch", ["--searcher", "es"], "torch"),
        ("cma", ["--searcher", "cma"], "cma"),
        ("filterpy", ["--allocator", "kalman"], "kalman"),
    ],
)
def test_a_missing_extra_is_named(tmp_path, blocked, args, extra):
    command = [*RUN, *args, "--out", tmp_path / "x"]
    if "--allocator" in args:
        command = [a for a in command if a != "uniform"]
        command.remove("--allocator")
    result = run_cli_process(command, prelude=without_module(blocked))
    err = result.stderr.decode()
    assert result.returncode == 2, err
    assert f'pip install "evalloc[{extra}]"' in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x").exists()


def test_the_ray_backend_without_ray_is_named(tmp_path):
    result = run_cli_process(
        [*GRID[:-3], "--backend", "ray", "--out", tmp_path / "g", "--no-progress"],
        prelude=without_module("ray"),
    )
    err = result.stderr.decode()
    assert result.returncode == 2 and 'pip install "evalloc[ray]"' in err, err


@pytest.mark.parametrize("value", ["0", "-3", "abc", "1.5", "0,4"])
def test_bad_hidden_layers_are_one_line(tmp_path, capsys, value):
    args = [*RUN, "--searcher", "cma", "--searcher-param", f"hidden={value}"]
    status, _, err = cli([*args, "--out", tmp_path / "x"], capsys)
    assert_one_line_error(status, err, "hidden must list positive layer sizes")


def test_one_hidden_layer_given_as_a_number_works(tmp_path, capsys):
    args = [*RUN, "--searcher", "cma", "--searcher-param", "hidden=4"]
    assert cli([*args, "--out", tmp_path / "x"], capsys)[0] == 0


def ray_grid(tmp_path, address, *more):
    flags = ["--backend", "ray", "--ray-address", address, *more, "--no-progress"]
    return [*GRID[:-3], *flags, "--out", tmp_path / "g"]


def test_ray_at_an_address_where_nothing_listens_is_one_line(tmp_path, capsys):
    pytest.importorskip("ray")
    with socket.socket() as s:  # a free port, closed again: connection refused
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    status, _, err = cli(ray_grid(tmp_path, f"127.0.0.1:{port}"), capsys)
    assert_one_line_error(status, err, "cannot reach the Ray cluster", "refused")
    status, _, err = cli(ray_grid(tmp_path, f"ray://127.0.0.1:{port}"), capsys)
    assert_one_line_error(status, err, "cannot reach the Ray cluster")


@pytest.mark.slow
def test_ray_at_an_address_that_never_answers_times_out(tmp_path):
    pytest.importorskip("ray")
    server = socket.socket()  # accepts connections, never speaks Ray
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    port = server.getsockname()[1]
    stop = threading.Event()

    def accept():
        server.settimeout(0.2)
        held = []
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                pass
        for c in held:
            c.close()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    try:
        result = run_cli_process(ray_grid(tmp_path, f"127.0.0.1:{port}", "--ray-timeout", "3"))
    finally:
        stop.set()
        thread.join()
        server.close()
    err = result.stderr.decode()
    assert result.returncode == 2, err
    assert "could not connect to the Ray cluster" in err and "within 3 s" in err, err
    assert "Traceback" not in err
    # The results lock was released: another grid may use the folder now.
    from evalloc.experiments.storage import locked_results

    with locked_results(tmp_path / "g"):
        pass


def test_ray_refusing_the_connection_is_one_line(tmp_path, capsys, monkeypatch):
    ray = pytest.importorskip("ray")

    def no_cluster(*args, **kwargs):
        raise ConnectionError(
            "Could not find any running Ray instance. Please specify the one to connect to "
            "by setting `--address` flag or `RAY_ADDRESS` environment variable.\nmore"
        )

    monkeypatch.setattr(ray, "init", no_cluster)
    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    status, _, err = cli(ray_grid(tmp_path, "auto"), capsys)
    assert_one_line_error(status, err, "Could not find any running Ray instance")


def test_an_ascii_only_terminal_gets_plain_text(tmp_path):
    out = tmp_path / "g"
    for args in ([*GRID, "--out", out], ["report", out]):
        result = run_cli_process(args, env={"PYTHONIOENCODING": "ascii"})
        assert result.returncode == 0, result.stderr.decode()
        result.stdout.decode("ascii")  # nothing but ASCII
    assert "+-" in result.stdout.decode()


@pytest.mark.skipif(sys.platform != "linux", reason="byte file names are a POSIX matter")
def test_a_results_path_with_non_utf8_bytes_works(tmp_path):
    out = os.fsencode(tmp_path) + b"/res\xff\xfeults"
    result = run_cli_process([*GRID, "--out", out, "--report"])
    assert result.returncode == 0, result.stderr.decode("utf-8", "replace")
    assert b"res\xff\xfeults" in result.stdout  # the name as it is on disk
    assert os.path.isfile(out + b"/report/report.md")
    result = run_cli_process([*GRID, "--out", out], env={"PYTHONIOENCODING": "ascii"})
    assert result.returncode == 0


def test_the_console_script_shows_no_traceback_for_a_refusal(tmp_path):
    (tmp_path / "P").mkdir()
    (tmp_path / "P" / "config.json").write_text("{}")
    result = run_cli_process([*RUN, "--out", tmp_path / "P"])
    err = result.stderr.decode()
    assert result.returncode == 2 and "Traceback" not in err and "config.json" in err
