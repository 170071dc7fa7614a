#!/usr/bin/env bash
# Install snakemj with its test dependencies into .venv and run the default test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q -e ".[test]"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
python -m pytest -q "$@"
