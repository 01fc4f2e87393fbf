"""The process around an ``evalloc`` command: :func:`main`, the console script.

It parses the command line, runs the command and turns what ends it into an exit
status and one line on stderr: invalid arguments and conditions of the machine (a
file system error, too little memory, a missing optional extra, an unreachable Ray
cluster) exit 2, a failed run 1, Ctrl-C 130 and SIGTERM 143 (handled as Ctrl-C is, so
finished runs are kept). Printing never fails: an ASCII-only terminal or a file name
that is not UTF-8 gets plain stand-ins (the ``evalloc-plain`` error handler, registered
when this module is imported).
"""

from __future__ import annotations

import argparse
import codecs
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from evalloc.cli.commands import COMMANDS
from evalloc.cli.parser import build_parser

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is: stop the runs, keep the finished ones, exit."""


_STOPPED_BY: list[int] = []  # the SIGTERMs received while a command ran


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into :class:`Terminated` (a KeyboardInterrupt) while a command runs,
    so that it stops as cleanly as Ctrl-C: workers stopped, finished runs kept."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # let the clean-up finish
        _STOPPED_BY.append(signum)  # Ray's waits re-raise it as a plain KeyboardInterrupt
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# What stands in for the report's symbols on a terminal that cannot show them.
_PLAIN = {
    "\u00b1": "+-",  # plus-minus
    "\u2248": "~",  # almost equal
    "\u03b5": "eps",  # epsilon
    "\u2014": "-",  # em dash
    "\u00d7": "x",  # multiplication sign
    "\u03c4": "tau",
    "\u03b1": "alpha",
}


def _plain_text(err: UnicodeError) -> tuple[bytes, int]:
    """Encoding error handler: the raw bytes of undecodable file names (surrogates),
    plain stand-ins for the report's symbols, backslash escapes for the rest."""
    assert isinstance(err, UnicodeEncodeError)
    out = []
    for char in err.object[err.start : err.end]:
        code = ord(char)
        if 0xDC80 <= code <= 0xDCFF:  # a byte of a non-UTF-8 name (surrogateescape)
            out.append(bytes([code - 0xDC00]))
        elif char in _PLAIN:
            out.append(_PLAIN[char].encode("ascii"))
        else:
            out.append(char.encode("ascii", "backslashreplace"))
    return b"".join(out), err.end


codecs.register_error("evalloc-plain", _plain_text)


def _safe_stdio() -> None:
    """Never fail to print: an ASCII-only terminal or a non-UTF-8 file name in a path
    gets plain stand-ins instead of a UnicodeEncodeError."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            try:
                reconfigure(errors="evalloc-plain")
            except (ValueError, OSError):  # closed or not reconfigurable
                pass


def _one_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[0] if lines else ""


def _os_error_text(err: OSError) -> str:
    """An OSError in one line: what failed and on which file."""
    what = err.strerror or _one_line(str(err)) or type(err).__name__
    names = [n for n in (err.filename, err.filename2) if n is not None]
    return f"{what}: {' -> '.join(map(str, names))}" if names else what


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``evalloc`` console script.

    Returns:
        The exit status: 0 on success; 2 for invalid arguments and for conditions of
        the machine (a file system error, too little memory, a missing optional extra,
        an unreachable Ray cluster), each said in one line; 1 when a run failed; 130
        when interrupted (Ctrl-C) and 143 when terminated (SIGTERM).
    """
    _safe_stdio()
    parser = build_parser()
    args = parser.parse_args(argv)  # argparse's own errors exit 2 with the usage
    from evalloc.core.extras import MissingExtraError
    from evalloc.experiments.backends import RunFailedError, interrupt_behind
    from evalloc.runtime.workers import EpisodeWorkerLost

    prefix = f"evalloc {args.command}: error:"
    try:
        with _sigterm_as_interrupt():
            return COMMANDS[args.command](args)
    except RunFailedError as err:
        cause = err.__cause__
        if isinstance(cause, (MemoryError, OSError, MissingExtraError)):  # the machine's
            detail = _os_error_text(cause) if isinstance(cause, OSError) else str(cause)
            print(f"{prefix} {_one_line(str(err))} ({detail or 'out of memory'})", file=sys.stderr)
            return EXIT_USAGE
        print(f"evalloc: error: {err}", file=sys.stderr)
        if cause is not None and not isinstance(cause, EpisodeWorkerLost):  # not a bug
            traceback.print_exception(cause, file=sys.stderr)
        return EXIT_FAILED
    except (ValueError, MissingExtraError) as err:  # validation, refusals, missing extras
        print(f"{prefix} {err}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError:
        print(f"{prefix} out of memory; {_memory_hint(args)}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:  # the file system or the network: no space, read-only, busy
        print(f"{prefix} {_os_error_text(err)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as err:
        return _stopped(err)
    except SystemError as err:  # a signal raised while numba's code called into Python
        interrupt = interrupt_behind(err)
        if interrupt is None:
            raise
        return _stopped(interrupt)
    finally:
        _STOPPED_BY.clear()


def _memory_hint(args: argparse.Namespace) -> str:
    """Which flags to lower after a MemoryError: the grid's number of runs when that is
    what was large, else the sizes of each run."""
    sizes = "--population, --episodes-per-generation, --champion-episodes"
    if args.command == "run":
        return f"lower {sizes}"
    runs = getattr(args, "seeds", None) or getattr(args, "runs", None)
    count = "--runs" if args.command == "reproduce" else "--seeds"
    if runs is not None and runs > 10_000:
        return f"{count} {runs:,} asks for {runs:,} runs per method; lower {count}"
    return f"lower {sizes}, {count} or --workers"


def _stopped(err: KeyboardInterrupt) -> int:
    """Say how the command was stopped (Ctrl-C or SIGTERM); the exit status for it."""
    terminated = isinstance(err, Terminated) or bool(_STOPPED_BY)
    stopped = "terminated (SIGTERM)" if terminated else "interrupted"
    print(
        f"evalloc: {stopped}; finished runs are saved, run the same command again to resume",
        file=sys.stderr,
    )
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
