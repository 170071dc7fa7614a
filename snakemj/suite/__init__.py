"""The snake as a dm_control task: ``snakemj.suite.load("snake", "forward")``.

Following dm_control's suite: a domain module (:mod:`snakemj.suite.snake`) with its
``Physics``, its ``Task`` and a ``SUITE`` of task constructors, and :func:`load`.
"""

from __future__ import annotations

from snakemj.params import ParameterError
from snakemj.suite import snake

DOMAINS = {"snake": snake}


def load(domain_name: str, task_name: str, *, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None):
    """A ``dm_control.rl.control.Environment`` of the named domain and task.

    Args:
        domain_name: ``snake``.
        task_name: a name of the domain's ``SUITE`` (``forward``).
        task_kwargs: the task constructor's arguments (``setup``, ``config``, ``random``).
        environment_kwargs: passed on to ``control.Environment``.

    Raises:
        ParameterError: for an unknown domain or task, naming those there are.
    """
    if domain_name not in DOMAINS:
        raise ParameterError(f"domain must be one of {', '.join(DOMAINS)}, got {domain_name!r}")
    tasks = DOMAINS[domain_name].SUITE
    if task_name not in tasks:
        raise ParameterError(f"task of {domain_name!r} must be one of {', '.join(tasks)}, "
                             f"got {task_name!r}")
    return tasks[task_name](**(task_kwargs or {}), environment_kwargs=environment_kwargs)
