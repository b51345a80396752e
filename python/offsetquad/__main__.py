"""``python -m offsetquad``: the same as the ``offsetquad`` command."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
