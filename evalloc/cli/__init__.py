"""The ``evalloc`` command: run one configuration, a grid, the report, or the paper.

::

    evalloc run --domain mountain-car --searcher neat --allocator softmax --out runs/one
    evalloc grid --domain scheduling --allocator uniform ie --seeds 5 --out results/mine
    evalloc grid --spec grid.json --out results/mine --backend processes
    evalloc report results/mine
    evalloc reproduce             # the paper's experiment, reduced: a few minutes
    evalloc reproduce --full      # the paper's protocol (about an hour on 2 cores for NEAT)

Invalid arguments (an unknown name, a negative count, an output path that is a file)
and conditions of the machine (a folder evalloc did not write, a file system that is
read-only or full, too little memory, a missing optional extra, an unreachable Ray
cluster) end with status 2 and a one-line message, checked before the first episode
where they can be, never a traceback. Interrupted grids (Ctrl-C, SIGTERM, SIGKILL) keep
their finished runs: the same command again resumes.

One idea a module: :mod:`~evalloc.cli.parser` (the command line's grammar),
:mod:`~evalloc.cli.configs` (the run or grid a command line asks for),
:mod:`~evalloc.cli.commands` (what each command does) and :mod:`~evalloc.cli.shell`
(the process around it: :func:`main`, signals, exit statuses, printing on any terminal).
"""

from evalloc.cli.commands import COMMANDS
from evalloc.cli.configs import UsageError, parse_assignment, parse_value
from evalloc.cli.parser import build_parser, folder_path, non_negative, positive
from evalloc.cli.shell import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    Terminated,
    main,
)

__all__ = [
    "COMMANDS",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "Terminated",
    "UsageError",
    "build_parser",
    "folder_path",
    "main",
    "non_negative",
    "parse_assignment",
    "parse_value",
    "positive",
]
