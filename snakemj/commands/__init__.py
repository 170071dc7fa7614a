"""Sub-commands of the ``snakemj`` command line beyond evaluate and validate.

Each module here defines ``add_parser(subparsers) -> None`` (registering one
sub-command whose ``func`` default is its runner) and ``run(args) -> int``.
They only parse arguments, call the library and write its results.
"""

import argparse
import math

PLUGINS: tuple[str, ...] = ("render", "reproduce")


def finite_number(text: str) -> float:
    """argparse type: a finite float, else a usage error naming the text."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value
