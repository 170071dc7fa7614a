"""Command line: ``snakemj evaluate | optimise | validate | render | view | reproduce`` (also ``python -m snakemj``).

Each sub-command is one module of this package with ``add_parser(subparsers)`` and
``run(args) -> int``; the options they share are defined once in :mod:`snakemj.cli.options`.
The command line only parses arguments, calls the library and writes its results. Every
error a user can cause ends here as one line on stderr and one of the exit statuses:

* 0: done;
* 1: some gaits failed (the simulation diverged; their rows say ``unstable``; ``render``
  writes no file then), or an optimised gait missed its target speed;
* 2: bad input: an option, a gait, a refused row of a gait table, an output path that
  cannot be written, a missing optional dependency;
* 3: no OpenGL back-end to render with (the message says what to install);
* 130: interrupted (Ctrl-C); a rerun of ``reproduce`` resumes from its cache.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

import snakemj

EXIT_OK = 0
EXIT_FAILED_GAITS = 1
EXIT_BAD_INPUT = 2
EXIT_NO_OPENGL = 3
EXIT_INTERRUPTED = 130
# One module per sub-command, in the order of the help.
COMMANDS: tuple[str, ...] = ("evaluate", "optimise", "validate", "render", "view", "reproduce",
                           "families")


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra to install."""


def require_extra(module: str, extra: str, feature: str) -> None:
    """Import ``module`` or raise :class:`MissingExtra` naming ``pip install "snakemj[extra]"``.

    Raises:
        MissingExtra: if ``module`` cannot be imported.
    """
    try:
        importlib.import_module(module)
    except ImportError:
        raise MissingExtra(f"{feature} needs {module}: pip install \"snakemj[{extra}]\"") from None


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each option's default, except where there is none to show."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default in (None, False, argparse.SUPPRESS) or "default" in (action.help or ""):
            return action.help or ""
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    """The ``snakemj`` parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="snakemj", formatter_class=HelpFormatter,
        description="Energy-optimal serpenoid gaits of a planar n-link snake robot, with "
                    "MuJoCo and an analytic model.",
        epilog="Exit status: 0 done, 1 some gaits failed, 2 bad input or unwritable output, "
               "3 no OpenGL back-end, 130 interrupted.",
    )
    parser.add_argument("--version", action="version", version=f"snakemj {snakemj.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"snakemj.cli.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``snakemj`` console script; returns the exit status."""
    from snakemj.files import OutputError
    from snakemj.output.gl import RenderBackendError
    from snakemj.params import ParameterError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ParameterError, OutputError) as exc:
        return _fail(str(exc), EXIT_BAD_INPUT)
    except RenderBackendError as exc:
        return _fail(str(exc), EXIT_NO_OPENGL)
    except MissingExtra as exc:
        return _fail(str(exc), EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        return _fail("interrupted", EXIT_INTERRUPTED)


def _fail(message: str, status: int) -> int:
    print(f"snakemj: error: {message}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
