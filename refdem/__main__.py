"""``python -m refdem ARGS``: the same as the ``refdem ARGS`` command (refdem.cli.main)."""

import sys

from refdem.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
