"""Former module of ``snakemj reproduce``; see :mod:`snakemj.cli.reproduce`."""

from snakemj.cli.reproduce import DEFAULT_OUT, add_parser, config_from, run  # noqa: F401
