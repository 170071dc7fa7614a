"""The package as a user installs it: its public names, no import-time side effects, package
data, metadata."""

import ast
import importlib
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import mujoco
import pytest

import snakemj
from snakemj.model.export import model_xml
from snakemj.model.mjcf import BASE_XML, MODELS_DIR
from snakemj.output import gl
from snakemj.params import Robot

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import json, os, sys
before = dict(os.environ)
import snakemj, snakemj.model.mjcf, snakemj.engine.evaluate, snakemj.cli, snakemj.output.render
print(json.dumps({"same": dict(os.environ) == before, "gl": os.environ.get("MUJOCO_GL")}))
"""


@pytest.mark.parametrize("mujoco_gl", [None, "egl"])
def test_import_leaves_the_environment_alone(mujoco_gl):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    if mujoco_gl:
        env["MUJOCO_GL"] = mujoco_gl
    proc = subprocess.run([sys.executable, "-W", "error::UserWarning", "-c", _PROBE], env=env,
                          capture_output=True, text=True, check=True)
    out = json.loads(proc.stdout)
    assert out["same"] and out["gl"] == mujoco_gl
    assert "DISPLAY" not in proc.stderr  # dm_control's GLFW probe is held off


def test_models_are_package_data():
    assert MODELS_DIR == Path(snakemj.__file__).parent / "model" / "xml"
    assert BASE_XML.is_file()
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "xml/*.xml" in config["tool"]["setuptools"]["package-data"]["snakemj.model"]


@pytest.mark.parametrize("ground", ["contact", "viscous"])
@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_exported_models_hold_the_bent_keyframe(ground, friction):
    """The exported files show a bent snake whose PD loop holds the pose (not a stick).

    Built with the installed MuJoCo and dm_control, as scripts/export_models.py writes them
    (tests/test_mujoco_backend.py checks that the committed files are exactly this text).
    """
    model = mujoco.MjModel.from_xml_string(model_xml(Robot(friction=friction), ground))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("bent").id)
    phi0 = data.qpos[3:].copy()
    assert abs(phi0).max() > 0.4
    for _ in range(250):
        mujoco.mj_step(model, data)
    assert abs(data.qpos[3:] - phi0).max() < 1e-3
    assert all(w.number == 0 for w in data.warning)


def test_declared_dependencies_cover_the_imports():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    declared = " ".join(config["project"]["dependencies"]).lower()
    for name in ("mujoco", "dm-control", "numpy", "scipy", "pymoo", "imageio", "pillow",
                 "matplotlib", "tqdm"):
        assert name in declared, name
    assert "dask" not in declared  # an extra
    assert config["project"]["optional-dependencies"]["dask"][0].startswith("dask[distributed]")
    assert any(d.startswith("mkdocs") for d in config["project"]["optional-dependencies"]["test"])


def test_macos_probes_cgl_and_mujoco_gl_cgl_is_accepted():
    tried = []
    assert gl.choose_backend(environ={}, probe=lambda b: tried.append(b), platform="darwin") == "cgl"
    assert tried == ["cgl"]
    assert gl.choose_backend(environ={"MUJOCO_GL": "cgl"}, probe=None) == "cgl"


def test_license_is_there():
    assert "MIT License" in (ROOT / "LICENSE").read_text()


def test_the_public_names_import_from_the_package():
    from snakemj import Gait, Robot, evaluate
    from snakemj.engine.evaluate import evaluate as engine_evaluate
    from snakemj.params import Gait as ParamsGait

    assert evaluate is engine_evaluate and Gait is ParamsGait
    assert Robot().n_links == 6


def test_every_public_name_resolves_to_its_module():
    assert len(snakemj.__all__) == len(set(snakemj.__all__))
    for name in snakemj.__all__:
        value = getattr(snakemj, name)
        if name != "__version__":
            assert value is getattr(importlib.import_module(snakemj._EXPORTS[name]), name), name
    for name in ("evaluate", "Evaluation", "Gait", "Robot", "Controller", "Simulation",
                 "SearchSpace", "ParameterError", "GridSpec", "compute_grid", "run_nsga2",
                 "render_gait", "__version__"):
        assert name in snakemj.__all__, name
    assert set(snakemj.__all__) <= set(dir(snakemj))
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        snakemj.no_such_name  # noqa: B018


def test_type_checkers_see_the_same_public_names():
    """The ``if TYPE_CHECKING:`` imports of ``snakemj/__init__.py`` are the lazy table."""
    tree = ast.parse(Path(snakemj.__file__).read_text())
    (block,) = [n for n in tree.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING"]
    seen = {alias.name: node.module for node in block.body if isinstance(node, ast.ImportFrom)
            for alias in node.names}
    assert seen == snakemj._EXPORTS


def test_import_loads_neither_numpy_nor_mujoco():
    probe = ("import sys, snakemj; print(sorted(m for m in sys.modules if m.split('.')[0] in "
             "('numpy', 'mujoco', 'dm_control', 'OpenGL') or m.startswith('snakemj.')))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_type_information_is_package_data():
    assert (Path(snakemj.__file__).parent / "py.typed").is_file()
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in config["tool"]["setuptools"]["package-data"]["snakemj"]
    extras = config["project"]["optional-dependencies"]
    assert extras["pandas"][0].startswith("pandas")
    assert any(d.startswith("pandas") for d in extras["test"])
