"""``python -m supercav``: see :mod:`supercav.cli`."""

import sys

from supercav.cli import main

if __name__ == "__main__":
    sys.exit(main())
