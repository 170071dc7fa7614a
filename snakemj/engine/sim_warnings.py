"""MuJoCo's warnings, gathered into one log line per batch instead of one line per step.

MuJoCo reports each diverging step ("Nan, Inf or huge value in QACC at DOF 2. The
simulation is unstable. Time = 0.0017.") through Python's ``logging`` on the ``absl``
logger, from every rollout thread: a batch of diverging gaits writes hundreds of lines. While
:func:`gathered` is active those records are held back, and at its end one WARNING on the
``snakemj`` logger says how many gaits of the batch diverged and which warnings MuJoCo gave
(each kind once, with its count). The gaits' own results say ``unstable``; nothing is lost
but the repetition.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import re
import threading
from collections.abc import Iterator

SOURCE = logging.getLogger("absl")  # where MuJoCo's Python bindings send its warnings
LOG = logging.getLogger("snakemj")
# The varying tail of a warning (the time, the degree of freedom) left out of its kind.
_DETAIL = re.compile(r"( at DOF \d+| Time = [-+0-9.eE]+\.?)")


def warning_kind(message: str) -> str:
    """The kind of a MuJoCo warning: its message without the step's time and degree of freedom."""
    return _DETAIL.sub("", message).strip()


class _Gather(logging.Filter):
    """Holds back every record of the source logger, counting them by kind."""

    def __init__(self) -> None:
        super().__init__()
        self.kinds: collections.Counter[str] = collections.Counter()
        self._lock = threading.Lock()

    def filter(self, record: logging.LogRecord) -> bool:
        with self._lock:
            self.kinds[warning_kind(record.getMessage())] += 1
        return False


def summary(kinds: collections.Counter, *, gaits: int, diverged: int) -> str:
    """The one line of a batch: gaits that diverged, each warning kind with its count."""
    said = "; ".join(f"{kind} ({count}x)" for kind, count in kinds.most_common())
    return f"MuJoCo: {diverged} of {gaits} gaits of a batch diverged; its warnings: {said}"


@contextlib.contextmanager
def gathered(gaits: int) -> Iterator[list[int]]:
    """Hold back MuJoCo's warnings within the block; log one line at its end if there were any.

    Args:
        gaits: gaits in the batch, for the line.

    Yields:
        A one-element list: set ``[0]`` to the number of gaits that diverged.
    """
    gather, diverged = _Gather(), [0]
    SOURCE.addFilter(gather)
    try:
        yield diverged
    finally:
        SOURCE.removeFilter(gather)
        if gather.kinds:
            LOG.warning(summary(gather.kinds, gaits=gaits, diverged=diverged[0]))
