"""``python -m jaxdt ...``: the same command line as the ``jaxdt`` script."""

import sys

from jaxdt.cli import main

if __name__ == "__main__":
    sys.exit(main())
