"""``python -m pvreplay``: the same command line as the ``pvreplay`` script (``cli.main``)."""

import sys

from pvreplay.cli import main

if __name__ == "__main__":
    sys.exit(main())
