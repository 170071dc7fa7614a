"""snakemj: energy-optimal serpenoid gaits of a planar snake robot in MuJoCo.

The names a user needs are here (:data:`__all__`): the parameters (``Robot``, ``Gait``,
``Controller``, ``Simulation``, ``SearchSpace``), the model chosen once (``Setup``), the
one scoring entry point ``evaluate`` and its ``Evaluation``, the grid (``GridSpec``, ``compute_grid``), NSGA-II
(``run_nsga2``), the optimal gait of any robot (``optimal_gait``), gait families beyond the
serpenoid (``family``, ``GaitFamily``, ``family_objective``, ``family_reference``,
``JointLimits``) and the video of a gait (``render_gait``). Each is imported from its
module when first used (``__version__`` read from the installed metadata), so ``import
snakemj`` loads neither numpy nor MuJoCo, and has no side effects: ``os.environ``
(``MUJOCO_GL`` included) is left as it is. The command line
is ``snakemj`` or ``python -m snakemj``.
"""

import importlib
from typing import TYPE_CHECKING

# Public name -> the module that defines it, imported on first use.
_EXPORTS: dict[str, str] = {
    "Robot": "snakemj.params",
    "Gait": "snakemj.params",
    "Controller": "snakemj.params",
    "Simulation": "snakemj.params",
    "SearchSpace": "snakemj.params",
    "ParameterError": "snakemj.params",
    "OutputError": "snakemj.files",
    "Setup": "snakemj.engine.setup",
    "family": "snakemj.physics.families",
    "GaitFamily": "snakemj.physics.families",
    "evaluate": "snakemj.engine.evaluate",
    "Evaluation": "snakemj.engine.evaluation",
    "GridSpec": "snakemj.study.grid",
    "GridData": "snakemj.study.grid",
    "compute_grid": "snakemj.study.grid",
    "load_grid": "snakemj.study.grid",
    "front_indices": "snakemj.study.pareto",
    "run_nsga2": "snakemj.study.optimize",
    "optimal_gait": "snakemj.study.optimal",
    "family_objective": "snakemj.study.families",
    "family_reference": "snakemj.study.families",
    "JointLimits": "snakemj.study.families",
    "OptimalGaits": "snakemj.study.optimal",
    "OptimizationResult": "snakemj.study.optimize",
    "render_gait": "snakemj.output.render",
    "RenderInfo": "snakemj.output.render",
    "GaitDivergedError": "snakemj.output.render",
    "RenderBackendError": "snakemj.output.gl",
}
__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:  # what type checkers see; at run time __getattr__ imports these
    __version__: str
    from snakemj.engine.evaluate import evaluate
    from snakemj.engine.evaluation import Evaluation
    from snakemj.engine.setup import Setup
    from snakemj.files import OutputError
    from snakemj.output.gl import RenderBackendError
    from snakemj.output.render import GaitDivergedError, RenderInfo, render_gait
    from snakemj.params import Controller, Gait, ParameterError, Robot, SearchSpace, Simulation
    from snakemj.physics.families import GaitFamily, family
    from snakemj.study.families import JointLimits, family_objective, family_reference
    from snakemj.study.grid import GridData, GridSpec, compute_grid, load_grid
    from snakemj.study.optimal import OptimalGaits, optimal_gait
    from snakemj.study.optimize import OptimizationResult, run_nsga2
    from snakemj.study.pareto import front_indices


def __getattr__(name: str) -> object:
    if name == "__version__":
        value: object = _version()
    elif name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
    else:
        raise AttributeError(f"module 'snakemj' has no attribute {name!r}")
    globals()[name] = value  # later look-ups find it without this function
    return value


def _version() -> str:
    import importlib.metadata

    try:
        return importlib.metadata.version("snakemj")
    except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
