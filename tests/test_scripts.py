"""The scripts of scripts/ import and parse their options, so that a rename breaks a test.

Each script is imported from its own folder (as ``python scripts/x.py`` runs it) and its
``main(["--help"])`` (where it has options) prints its usage and exits 0; the benchmarks'
shared options are there.
``.ci/run slow`` runs every benchmark in its ``--quick`` mode, which calls the engine itself.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
ALL = sorted(p.stem for p in SCRIPTS.glob("*.py") if not p.stem.startswith("_"))
BENCHMARKS = [name for name in ALL if name.startswith("benchmark")]
# The scripts with options (the others, such as export_models, run on being called).
PARSING = [name for name in ALL if "argparse" in (SCRIPTS / f"{name}.py").read_text()]


@pytest.fixture
def scripts_path(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPTS))


def test_every_benchmark_is_listed():
    assert "benchmark" in BENCHMARKS and len(BENCHMARKS) >= 8, BENCHMARKS


@pytest.mark.parametrize("name", ALL)
def test_script_imports(name, scripts_path):
    assert callable(importlib.import_module(name).main)


@pytest.mark.parametrize("name", PARSING)
def test_script_prints_its_help(name, scripts_path, capsys, monkeypatch):
    module = importlib.import_module(name)
    monkeypatch.setattr(sys, "argv", [f"{name}.py", "--help"])  # a main() that reads sys.argv
    with pytest.raises(SystemExit) as exit_:
        module.main(["--help"]) if inspect.signature(module.main).parameters else module.main()
    assert exit_.value.code == 0
    assert "usage:" in capsys.readouterr().out


@pytest.mark.parametrize("name", BENCHMARKS)
def test_benchmark_takes_the_shared_options(name, scripts_path, capsys):
    module = importlib.import_module(name)
    with pytest.raises(SystemExit):
        module.main(["--help"])
    usage = capsys.readouterr().out
    for option in ("--out", "--repeats", "--quick"):
        assert option in usage, f"{name} lacks {option}"


def test_quick_mode_writes_no_files_unless_asked(scripts_path, tmp_path):
    bench = importlib.import_module("_bench")
    parser = argparse.ArgumentParser()
    bench.add_options(parser, repeats=5)
    args = bench.parse(parser, ["--quick"])
    assert args.out == "-" and args.repeats == 1
    args = bench.parse(parser, ["--quick", "--out", str(tmp_path)])
    assert args.out == str(tmp_path)
    assert bench.parse(parser, []).repeats == 5
    bench.write_outputs("probe", "| a |", {"a": 1}, str(tmp_path))
    assert (tmp_path / "probe.md").read_text() == "| a |\n"
    assert (tmp_path / "probe.json").exists()

