"""The ``--scheduler`` option of the simulating commands, and the evaluator it chooses.

``reproduce`` and ``validate`` take ``--scheduler tcp://HOST:PORT`` (or read
``SNAKEMJ_SCHEDULER``) and hand the :class:`~snakemj.engine.evaluators.Evaluator` it
gives to the library: a Dask cluster's, or this process's where neither is set.
"""

from __future__ import annotations

import argparse

from snakemj.cli import require_extra
from snakemj.engine.distributed import SCHEDULER_ENV, scheduler_address
from snakemj.engine.evaluators import Evaluator, evaluator_for


def add_scheduler_option(parser: argparse.ArgumentParser, *, what: str) -> None:
    """Add ``--scheduler`` to ``parser``; ``what`` says what it sends to the cluster."""
    parser.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT",
        help=f"simulate {what} on a Dask cluster through its scheduler (or set "
             f"{SCHEDULER_ENV}; an empty value runs here); the numbers equal a local run's. "
             "Needs snakemj[dask]")


def evaluator_from(args: argparse.Namespace) -> Evaluator:
    """The evaluator of ``--scheduler`` (or ``SNAKEMJ_SCHEDULER``): a cluster's or this process's.

    Raises:
        ParameterError: for a malformed address.
        MissingExtra: if a scheduler is given and Dask's ``distributed`` is not installed.
    """
    if scheduler_address(args.scheduler) is not None:
        require_extra("distributed", "dask", "--scheduler")
    return evaluator_for(args.scheduler)
