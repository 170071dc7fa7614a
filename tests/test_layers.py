"""Imports run one way: each layer of the package uses only the layers below it.

From the bottom up: the base (``snakemj.params``, ``snakemj.files`` and any other module
directly under ``snakemj/`` but the two below), then the subpackages in :data:`LAYERS`,
then the package's face (``snakemj/__init__.py``, whose public names load lazily) and
``snakemj/__main__.py``. A module may import from its own layer and the ones below it.
Every import counts, at any depth: one inside a function is a dependency all the same.

``import snakemj`` itself counts as the base: loading the package runs only its own
``__init__``, which imports nothing of the package until a public name is used
(:func:`test_importing_the_package_loads_none_of_its_modules`); ``from snakemj import NAME``
counts as an import of the module that defines NAME.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import snakemj

PACKAGE = Path(snakemj.__file__).resolve().parent
# The subpackages from the bottom up (docs/index.md, "How the pieces fit").
LAYERS: tuple[str, ...] = ("physics", "model", "engine", "study", "pipeline", "output", "envs",
                           "suite", "cli")
BASE = 0
TOP = len(LAYERS) + 1
TOP_MODULES = ("__main__",)  # directly under snakemj/, above every layer (with __init__)


def module_name(path: Path) -> str:
    """``snakemj/physics/orbit.py`` -> ``snakemj.physics.orbit`` (a package: its folder)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts.pop()
    return ".".join(parts)


def rank(module: str, *, importer: bool = False) -> int:
    """The layer of a module of the package: BASE, 1 .. len(LAYERS), or TOP.

    ``snakemj`` itself is the face (TOP) where it imports, and the base where it is
    imported: its eager part imports nothing of the package.
    """
    parts = module.split(".")
    if len(parts) == 1:
        return TOP if importer else BASE
    if parts[1] in LAYERS:
        return LAYERS.index(parts[1]) + 1
    return TOP if parts[1] in TOP_MODULES else BASE


def _is_module(dotted: str) -> bool:
    path = PACKAGE.parent.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _target(module: str, name: str) -> str:
    """The module ``from module import name`` depends on."""
    if _is_module(f"{module}.{name}"):
        return f"{module}.{name}"
    if module == "snakemj" and name in snakemj._EXPORTS:
        return snakemj._EXPORTS[name]
    return module


def imports(source: str, module: str, *, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, module) for every import of a module of the package in ``source``, at any depth.

    Args:
        source: the Python text of ``module``.
        module: its dotted name, which resolves relative imports.
        is_package: whether ``module`` is a package's ``__init__``.
    """
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = module.split(".")[: len(module.split(".")) - node.level + is_package]
                base = ".".join(parent + ([node.module] if node.module else []))
            found += [(node.lineno, _target(base, alias.name)) for alias in node.names]
    return [(line, name) for line, name in found if name.split(".")[0] == "snakemj"]


def upward_imports(source: str, module: str, *, is_package: bool = False) -> list[str]:
    """One line for each import in ``source`` of a module in a layer above ``module``'s."""
    own = rank(module, importer=True)
    return [f"{module} (layer {_layer(own)}) imports {target} (layer {_layer(rank(target))}), "
            f"line {line}"
            for line, target in imports(source, module, is_package=is_package)
            if rank(target) > own]


def _layer(r: int) -> str:
    return "base" if r == BASE else "top" if r == TOP else LAYERS[r - 1]


def test_every_import_runs_down_the_layers():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        bad += upward_imports(path.read_text(encoding="utf-8"), module_name(path),
                              is_package=path.name == "__init__.py")
    assert not bad, "imports that run back up the layers:\n" + "\n".join(bad)


def test_every_subpackage_is_a_layer():
    subpackages = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert subpackages == set(LAYERS), "a new subpackage must be placed in LAYERS"
    assert {"params", "files", "__init__", *TOP_MODULES} <= {p.stem for p in PACKAGE.glob("*.py")}


@pytest.mark.parametrize("source", [
    "from snakemj.engine.measure import CycleMeter",
    "import snakemj.cli",
    "def f():\n    if True:\n        from snakemj.study import grid\n",
    "from ..engine import measure",
    "from snakemj import evaluate",
])
def test_the_check_finds_an_upward_import_wherever_it_is(source):
    (found,) = upward_imports(source, "snakemj.physics.orbit")
    assert found.startswith("snakemj.physics.orbit (layer physics) imports snakemj.")


@pytest.mark.parametrize("source,module", [
    ("from snakemj.physics import orbit\nfrom snakemj.params import Robot", "snakemj.engine.evaluate"),
    ("from . import measure", "snakemj.engine.evaluate"),
    ("import snakemj\nfrom snakemj import __version__", "snakemj.files"),
    ("from snakemj.cli import main", "snakemj.__main__"),
    ("from snakemj.output.render import render_gait", "snakemj"),
])
def test_the_check_lets_downward_and_sideways_imports_pass(source, module):
    assert upward_imports(source, module) == []


def test_the_base_imports_no_layer():
    assert upward_imports("from snakemj.engine.evaluate import FIELDS", "snakemj.params")


def test_importing_the_package_loads_none_of_its_modules():
    probe = "import sys, snakemj; print(sorted(m for m in sys.modules if m.startswith('snakemj.')))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
