"""snakemj: energy-optimal serpenoid gaits of a planar snake robot in MuJoCo.

Importing the package has no side effects: ``os.environ`` (``MUJOCO_GL`` included) is
left as it is. The command line is ``snakemj`` or ``python -m snakemj``.
"""

import importlib.metadata as _metadata

try:
    __version__: str = _metadata.version("snakemj")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
