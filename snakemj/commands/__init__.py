"""Former home of the ``render`` and ``reproduce`` sub-commands, now in :mod:`snakemj.cli`.

Kept so that existing imports keep working; new code imports from :mod:`snakemj.cli`.
"""

from snakemj.cli.options import finite_number  # noqa: F401
