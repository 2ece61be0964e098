"""``python -m refdem ARGS``: the same as the ``refdem ARGS`` command (refdem.cli.entry)."""

import sys

from refdem.cli import entry

if __name__ == "__main__":
    sys.exit(entry())
