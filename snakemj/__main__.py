"""``python -m snakemj``: the same command line as the ``snakemj`` script."""

import sys

from snakemj.cli import main

if __name__ == "__main__":
    sys.exit(main())
