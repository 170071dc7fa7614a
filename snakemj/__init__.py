"""snakemj: energy-optimal serpenoid gaits of a planar snake robot in MuJoCo."""

import os as _os

# dm_control (used here for PyMJCF only) probes GLFW at import when MUJOCO_GL is
# unset, which prints a DISPLAY warning on every headless run. Until something
# renders, no GL back-end is needed: say so, and mark it as our default so that
# snakemj.gl still chooses the real back-end (EGL, then OSMesa) when rendering.
GL_DEFAULTED_ENV = "SNAKEMJ_GL_DEFAULTED"
if not _os.environ.get("MUJOCO_GL") and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "disable"
    _os.environ[GL_DEFAULTED_ENV] = "1"
