"""Sub-commands of the ``snakemj`` command line beyond evaluate and validate.

Each module here defines ``add_parser(subparsers) -> None`` (registering one
sub-command whose ``func`` default is its runner) and ``run(args) -> int``.
They only parse arguments, call the library and write its results.
"""

PLUGINS: tuple[str, ...] = ("render", "reproduce")
