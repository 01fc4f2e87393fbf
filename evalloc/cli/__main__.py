"""``python -m evalloc.cli``: the ``evalloc`` command, as the console script runs it."""

import sys

from evalloc.cli.shell import main

if __name__ == "__main__":  # not when a documentation tool imports every module
    sys.exit(main())
